"""Marching paths: jets against closed forms and finite differences, splines' smoothness and
ends, and the PolyHarmonic forms the exact engine relies on."""

from __future__ import annotations

import numpy as np
import pytest

from formtrack.paths import Circle, Formula, Lemniscate, Line, PolyHarmonic, Waypoints

T = np.linspace(-3.1, 17.3, 103)


def _fd(path, t, h=1e-4):
    """Fourth-order central differences of m (for dm) and of dm (for ddm)."""

    def d(f):
        return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)

    return d(lambda s: path.jet(s)[0]), d(lambda s: path.jet(s)[1])


# --------------------------------------------------------------------------------------------
# analytic paths
# --------------------------------------------------------------------------------------------


def test_circle_closed_form(circle):
    c, R, w, ph = np.array([2.1, -0.7]), 1.3, 0.37, 0.4
    m, dm, ddm = circle.jet(T)
    th = w * T + ph
    np.testing.assert_allclose(m, c + R * np.stack([np.cos(th), np.sin(th)], -1), atol=1e-14)
    np.testing.assert_allclose(dm, R * w * np.stack([-np.sin(th), np.cos(th)], -1), atol=1e-14)
    np.testing.assert_allclose(ddm, -R * w * w * np.stack([np.cos(th), np.sin(th)], -1), atol=1e-14)
    # geometry: on the circle, speed R w, centripetal acceleration R w^2 toward the center
    np.testing.assert_allclose(np.linalg.norm(m - c, axis=-1), R, rtol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(dm, axis=-1), R * w, rtol=1e-14)
    np.testing.assert_allclose(ddm, -w * w * (m - c), atol=1e-14)
    # counter-clockwise for omega > 0: (m - c) x dm > 0
    cross = (m - c)[:, 0] * dm[:, 1] - (m - c)[:, 1] * dm[:, 0]
    assert np.all(cross > 0)
    np.testing.assert_allclose(circle(0.0), c + R * np.array([np.cos(ph), np.sin(ph)]), atol=1e-15)


def test_line_closed_form(line):
    m, dm, ddm = line.jet(T)
    np.testing.assert_allclose(m, line.start + T[:, None] * line.velocity, atol=1e-14)
    np.testing.assert_allclose(dm, np.broadcast_to(line.velocity, (T.size, 2)), atol=0)
    np.testing.assert_array_equal(ddm, 0.0)


def test_lemniscate_closed_form(lemniscate):
    c, a, w = np.array([-0.5, 1.2]), 1.6, 0.29
    m, dm, ddm = lemniscate.jet(T)
    th = w * T
    np.testing.assert_allclose(
        m, c + a * np.stack([np.sin(th), np.sin(th) * np.cos(th)], -1), atol=1e-14
    )
    # Gerono: (x - cx)^4 = a^2 ((x - cx)^2 - (y - cy)^2)
    x, y = (m - c).T
    np.testing.assert_allclose(x**4, a * a * (x * x - y * y), atol=1e-13)
    np.testing.assert_allclose(dm[:, 0], a * w * np.cos(th), atol=1e-14)
    np.testing.assert_allclose(dm[:, 1], a * w * np.cos(2 * th), atol=1e-14)
    np.testing.assert_allclose(ddm[:, 0], -a * w * w * np.sin(th), atol=1e-14)
    np.testing.assert_allclose(ddm[:, 1], -2 * a * w * w * np.sin(2 * th), atol=1e-14)
    # starts at the center heading along +x; one lap takes 2 pi / omega
    np.testing.assert_allclose(lemniscate(0.0), c, atol=1e-15)
    assert lemniscate.jet(0.0)[1][0] > 0 and abs(lemniscate.jet(0.0)[1][1]) == pytest.approx(a * w)
    np.testing.assert_allclose(lemniscate(T + 2 * np.pi / w), m, atol=1e-12)


@pytest.mark.parametrize("path_name", ["circle", "line", "lemniscate"])
def test_jet_against_finite_differences(path_name, request):
    path = request.getfixturevalue(path_name)
    m, dm, ddm = path.jet(T)
    dm_fd, ddm_fd = _fd(path, T)
    np.testing.assert_allclose(dm, dm_fd, atol=1e-9)
    np.testing.assert_allclose(ddm, ddm_fd, atol=1e-9)
    np.testing.assert_array_equal(path(T), m)


@pytest.mark.parametrize("path_name", ["circle", "line", "lemniscate"])
def test_jet_shapes(path_name, request):
    path = request.getfixturevalue(path_name)
    for t in (0.7, np.array(0.7), np.zeros(4), np.zeros((3, 4))):
        shape = (*np.shape(t), 2)
        for part in path.jet(t):
            assert part.shape == shape
    # scalar = element of the vector
    for a, b in zip(path.jet(2.3), path.jet(np.array([1.0, 2.3])), strict=True):
        np.testing.assert_allclose(a, b[1], atol=1e-15)


@pytest.mark.parametrize("path_name", ["circle", "line", "lemniscate"])
def test_polyharmonic_jet_equals_path_jet(path_name, request):
    path = request.getfixturevalue(path_name)
    h = path.harmonics()
    assert isinstance(h, PolyHarmonic)
    assert np.all(h.omegas != 0)
    for a, b in zip(h.jet(T), path.jet(T), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-13)
    tt = np.zeros((2, 3))
    for a, b in zip(h.jet(tt), path.jet(tt), strict=True):
        assert a.shape == b.shape == (2, 3, 2)
        np.testing.assert_allclose(a, b, atol=1e-14)


@pytest.mark.parametrize(
    "path",
    [
        Circle(np.array([0.4, -2.2]), 0.8, -0.55, -1.1),  # clockwise
        Circle(np.array([0.4, -2.2]), 0.8, 0.0, 2.0),  # standing still
        Lemniscate(np.array([3.0, 0.5]), 2.4, -0.41),
        Lemniscate(np.array([3.0, 0.5]), 2.4, 0.0),
        Line(np.array([1.5, 0.0]), np.array([0.0, 0.0])),
    ],
)
def test_polyharmonic_edge_cases(path):
    h = path.harmonics()
    for a, b in zip(h.jet(T), path.jet(T), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-13)
    dm_fd, ddm_fd = _fd(path, T)
    np.testing.assert_allclose(path.jet(T)[1], dm_fd, atol=1e-9)
    np.testing.assert_allclose(path.jet(T)[2], ddm_fd, atol=1e-9)


def test_polyharmonic_by_hand():
    """m = p0 + p1 t + Re(M e^{iwt}) with two frequencies, derivatives coded here."""
    p0, p1 = np.array([0.3, -0.2]), np.array([0.15, 0.05])
    w = np.array([0.7, 1.9])
    M = np.array([[0.5 + 0.2j, -0.1j], [0.3, 0.25 - 0.4j]])
    h = PolyHarmonic(p0, p1, w, M)
    m, dm, ddm = h.jet(T)
    E = np.exp(1j * w[None, :] * T[:, None])  # (T, K)
    want_m = p0 + p1 * T[:, None] + np.real(E @ M)
    want_dm = p1 + np.real((1j * w * E) @ M)
    want_ddm = np.real((-(w**2) * E) @ M)
    np.testing.assert_allclose(m, want_m, atol=1e-14)
    np.testing.assert_allclose(dm, want_dm, atol=1e-14)
    np.testing.assert_allclose(ddm, want_ddm, atol=1e-14)


def test_formula_equals_circle(circle):
    f = Formula.parse("2.1 + 1.3*cos(0.37*t + 0.4)", "-0.7 + 1.3*sin(0.37*t + 0.4)")
    for a, b in zip(f.jet(T), circle.jet(T), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-13)
    assert f.harmonics() is None


def test_formula_jet_against_finite_differences():
    f = Formula.parse("0.4*t + exp(-0.3*t)*sin(1.3*t)", "atan(0.5*t) - 0.2*t*t")
    dm_fd, ddm_fd = _fd(f, T)
    np.testing.assert_allclose(f.jet(T)[1], dm_fd, atol=1e-7)
    np.testing.assert_allclose(f.jet(T)[2], ddm_fd, atol=1e-7)


# --------------------------------------------------------------------------------------------
# waypoints
# --------------------------------------------------------------------------------------------

TIMES = np.array([0.0, 1.3, 2.1, 3.7, 5.0])
POINTS = np.array([[0.2, 1.0], [1.5, -0.3], [2.2, 0.8], [3.1, 2.0], [4.0, 1.1]])


@pytest.mark.parametrize("ends", ["natural", "clamped"])
def test_waypoints_pass_through_points(ends):
    w = Waypoints(TIMES, POINTS, ends)
    np.testing.assert_allclose(w(TIMES), POINTS, atol=1e-14)
    assert w.harmonics() is None


def _one_sided(w, t, side, eps=1e-9):
    s = t + side * eps
    return w.jet(np.array([s]))


@pytest.mark.parametrize("ends", ["natural", "clamped", "periodic"])
def test_waypoints_are_c2_at_interior_knots(ends):
    pts = POINTS.copy()
    if ends == "periodic":
        pts[-1] = pts[0]
    w = Waypoints(TIMES, pts, ends)
    for tk in TIMES[1:-1]:
        left, right = _one_sided(w, tk, -1), _one_sided(w, tk, +1)
        for L, R, tol in zip(left, right, (1e-8, 1e-7, 1e-6), strict=True):
            np.testing.assert_allclose(L, R, atol=tol)
    # and the pieces really differ: the third derivative (constant on each cubic piece) jumps
    # at some knot, so a single global cubic would not pass for this spline
    jumps = []
    for tk in TIMES[1:-1]:
        d3 = [
            (w.jet(np.array([tk + s * 1e-5]))[2] - w.jet(np.array([tk + s * 1e-4]))[2])
            / (s * -9e-5)
            for s in (-1, 1)
        ]
        jumps.append(np.abs(d3[1] - d3[0]).max())
    assert max(jumps) > 1e-2


def test_waypoints_jet_against_finite_differences_inside():
    for ends, pts in (
        ("natural", POINTS),
        ("clamped", POINTS),
        ("periodic", np.vstack([POINTS[:-1], POINTS[:1]])),
    ):
        w = Waypoints(TIMES, pts, ends)
        # stay away from the knots, where ddm has kinks
        t = np.array([0.4, 0.9, 1.7, 2.8, 3.3, 4.2, 4.6])
        dm_fd, ddm_fd = _fd(w, t, h=1e-4)
        np.testing.assert_allclose(w.jet(t)[1], dm_fd, atol=1e-8)
        np.testing.assert_allclose(w.jet(t)[2], ddm_fd, atol=1e-7)


def test_natural_ends_extrapolate_linearly_and_stay_c2():
    w = Waypoints(TIMES, POINTS, "natural")
    t0, t1 = TIMES[0], TIMES[-1]
    m0, v0, a0 = (x[0] for x in w.jet(np.array([t0])))
    m1, v1, a1 = (x[0] for x in w.jet(np.array([t1])))
    np.testing.assert_allclose(a0, 0.0, atol=1e-12)  # natural: zero curvature at the ends
    np.testing.assert_allclose(a1, 0.0, atol=1e-12)
    before = np.array([-2.5, -0.7, -1e-9])
    after = np.array([t1 + 1e-9, 6.1, 9.4])
    mb, vb, ab = w.jet(before)
    ma, va, aa = w.jet(after)
    np.testing.assert_allclose(mb, m0 + v0 * (before - t0)[:, None], atol=1e-12)
    np.testing.assert_allclose(vb, np.broadcast_to(v0, vb.shape), atol=1e-12)
    np.testing.assert_array_equal(ab, 0.0)
    np.testing.assert_allclose(ma, m1 + v1 * (after - t1)[:, None], atol=1e-12)
    np.testing.assert_allclose(va, np.broadcast_to(v1, va.shape), atol=1e-12)
    np.testing.assert_array_equal(aa, 0.0)
    # the velocity at the ends is the spline's own (not zero), so this is a real extrapolation
    assert np.linalg.norm(v0) > 0.1 and np.linalg.norm(v1) > 0.1
    # C2 across the ends
    for tk in (t0, t1):
        for L, R in zip(_one_sided(w, tk, -1), _one_sided(w, tk, +1), strict=True):
            np.testing.assert_allclose(L, R, atol=1e-7)


def test_clamped_ends_hold_the_end_points():
    w = Waypoints(TIMES, POINTS, "clamped")
    _, v0, _ = w.jet(np.array([TIMES[0]]))
    _, v1, _ = w.jet(np.array([TIMES[-1]]))
    np.testing.assert_allclose(v0, 0.0, atol=1e-13)
    np.testing.assert_allclose(v1, 0.0, atol=1e-13)
    out = np.array([-4.0, -0.3, 5.2, 11.0])
    m, dm, ddm = w.jet(out)
    np.testing.assert_allclose(m, [POINTS[0], POINTS[0], POINTS[-1], POINTS[-1]], atol=1e-14)
    np.testing.assert_array_equal(dm, 0.0)
    np.testing.assert_array_equal(ddm, 0.0)
    # C1 across the ends: position and velocity continuous
    for tk in (TIMES[0], TIMES[-1]):
        L, R = _one_sided(w, tk, -1), _one_sided(w, tk, +1)
        np.testing.assert_allclose(L[0], R[0], atol=1e-8)
        np.testing.assert_allclose(L[1], R[1], atol=1e-7)


def test_periodic_repeats():
    pts = POINTS.copy()
    pts[-1] = pts[0]
    w = Waypoints(TIMES, pts, "periodic")
    period = TIMES[-1] - TIMES[0]
    t = np.linspace(0.05, 4.95, 23)
    for shift in (period, 3 * period, -period, -2 * period):
        for a, b in zip(w.jet(t + shift), w.jet(t), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-11)
    # C2 across the wrap point
    for tk in (TIMES[0], TIMES[-1], TIMES[-1] + period):
        for L, R, tol in zip(
            _one_sided(w, tk, -1), _one_sided(w, tk, +1), (1e-8, 1e-7, 1e-6), strict=True
        ):
            np.testing.assert_allclose(L, R, atol=tol)
    np.testing.assert_allclose(w(TIMES), pts, atol=1e-14)


def test_periodic_needs_closed_points():
    with pytest.raises(ValueError):
        Waypoints(TIMES, POINTS, "periodic")


def test_waypoints_offset_times_and_scalar_input():
    """Times not starting at 0: extrapolation and wrapping are relative to times[0]."""
    times = TIMES + 2.5
    w = Waypoints(times, POINTS, "natural")
    np.testing.assert_allclose(w(times), POINTS, atol=1e-14)
    m0, v0, _ = w.jet(np.array([2.5]))
    np.testing.assert_allclose(w(np.array([1.0])), m0 + v0 * (1.0 - 2.5), atol=1e-12)
    for part in w.jet(3.0):
        assert part.shape == (2,)
    pts = POINTS.copy()
    pts[-1] = pts[0]
    wp = Waypoints(times, pts, "periodic")
    np.testing.assert_allclose(wp(np.array([1.0])), wp(np.array([6.0])), atol=1e-12)
