"""Scenario files a hostile user could write (issue 10, items 3, 7, 15, 16): YAML 1.2 numbers,
keys that are lists, deep nesting, huge integers, aliases, FIFOs and devices, sizes; each one
line, exit 2, from the API and from the command line. And two properties: a scenario's YAML
round trip is the identity, and every float's repr reads back as that float."""

from __future__ import annotations

import math
import os
import threading
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formtrack.cli import main
from formtrack.errors import ScenarioError
from formtrack.files import MAX_USER_FILE_BYTES, read_user_text
from formtrack.files.yaml12 import MAX_DEPTH, MAX_INT_DIGITS, dump_yaml, load_yaml
from formtrack.scenario import load_calibration, load_scenario, parse_scenario

BASE = """name: short
robots: {model: point, initial: [[-1.2, 3.1], [2.4, 1.7], [0.3, -0.8], [2.2, 5.3]]}
formation: {offsets: [[0, -1.5], [-1.1, 0.6], [0.4, 0.9]]}
path: {type: circle, center: [1.1, -0.4], radius: 1.3, omega: 0.37, phase: 0.4}
control: {law: gamma2, velocities: approximate, k: 1.7, km: 0.6, tau: TAU, filter_init: zero}
simulation: {mode: continuous, t_final: 4, output_dt: 0.05}
"""


def _with_tau(text: str) -> str:
    return BASE.replace("TAU", text)


# --- YAML 1.2 numbers (item 3) ------------------------------------------------------------

NUMBERS = [
    ("5e-3", 0.005),
    ("1e9", 1e9),
    (".5", 0.5),
    ("-1E+3", -1000.0),
    ("+2.5e-2", 0.025),
    ("2.", 2.0),
    ("1.7", 1.7),
    ("017", 17),  # decimal in YAML 1.2 (octal 15 in 1.1)
    ("0o17", 15),
    ("0x1F", 31),
    ("-0", 0),
    ("+12", 12),
    (".inf", math.inf),
    ("-.Inf", -math.inf),
    ("1_000", "1_000"),  # YAML 1.2 has no digit separators: a string
    ("0b101", "0b101"),
    ("12:30", "12:30"),  # no sexagesimal numbers
    ("2024-01-01", "2024-01-01"),  # no implicit dates
    ("yes", "yes"),  # YAML 1.2 booleans are true/false only
    ("True", True),
    ("FALSE", False),
    ("~", None),
    ("", None),
    ("Null", None),
]


@pytest.mark.parametrize(("literal", "value"), NUMBERS)
def test_yaml12_scalars(literal: str, value: object) -> None:
    assert load_yaml(f"a: {literal}\n", "f.yaml") == {"a": value}


def test_yaml12_nan() -> None:
    assert math.isnan(load_yaml("a: .nan\n", "f.yaml")["a"])


@pytest.mark.parametrize(("literal", "tau"), [("5e-3", 0.005), (".25", 0.25), ("3E-1", 0.3)])
def test_scenario_reads_exponent_numbers(tmp_path: Path, literal: str, tau: float) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(_with_tau(literal))
    assert load_scenario(f).control.tau == tau


@pytest.mark.parametrize(
    ("literal", "message"),
    [
        (".inf", r"control\.tau must be a finite number, got inf"),
        ("-.inf", r"control\.tau must be a finite number, got -inf"),
        (".nan", r"control\.tau must be a finite number, got nan"),
        ("1_000", r"control\.tau must be a number, got '1_000'"),
        ("1e999", r"line 5, column \d+: 1e999 is beyond the range of a double"),
        ("-1e400", r"-1e400 is beyond the range of a double"),
    ],
)
def test_numbers_that_make_no_sense_are_refused(literal: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(load_yaml(_with_tau(literal), "f.yaml"), "f.yaml")


# --- malformed files (item 7) -------------------------------------------------------------

DEEP_BLOCK = "".join(f"{' ' * i}a:\n" for i in range(5000)) + " " * 5000 + "a: 1\n"
LAUGHS = "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 10)}]\n" for i in range(7)
)

BAD_FILES = [
    ("list key", "? [a, b]\n: 1\n", r"line 1, column 3: a key must be a plain value, got a list"),
    ("mapping key", "? {a: 1}\n: 1\n", r"a key must be a plain value, got a mapping"),
    ("flow list key", "{[1, 2]: 3}\n", r"a key must be a plain value, got a list"),
    ("deep flow", "[" * 5000 + "]" * 5000, rf"nesting deeper than {MAX_DEPTH} levels"),
    ("deep block", DEEP_BLOCK, rf"nesting deeper than {MAX_DEPTH} levels"),
    ("huge integer", "a: " + "7" * 5000 + "\n", r"an integer of 5000 digits is too long"),
    ("huge negative", "a: -" + "7" * 400 + "\n", r"an integer of 400 digits is too long"),
    ("recursive alias", "a: &x [1, *x]\n", r"an alias refers to its own anchor"),
    ("billion laughs", LAUGHS, r"more than 4000000 values once aliases are expanded"),
    ("duplicate key", "control: {k: 1, k: 2}\n", r"duplicate key 'k'"),
    (
        "python tag",
        "a: !!python/object/apply:os.system [ls]\n",
        r"could not determine a constructor",
    ),
    ("unclosed", "a: [1, 2\n", r"invalid YAML at line 2"),
    ("tab indent", "a:\n\t- 1\n", r"invalid YAML at line 2"),
]


@pytest.mark.parametrize(
    ("text", "message"), [c[1:] for c in BAD_FILES], ids=[c[0] for c in BAD_FILES]
)
def test_malformed_yaml_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str
) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(f)
    assert main(["validate", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"formtrack: error: {f}: invalid YAML")


def test_max_int_digits_itself_is_read() -> None:
    assert load_yaml("a: " + "1" * MAX_INT_DIGITS, "f") == {"a": int("1" * MAX_INT_DIGITS)}


def _fifo(tmp_path: Path) -> Path:
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    return fifo


def _sparse(tmp_path: Path) -> Path:
    big = tmp_path / "big.yaml"
    with open(big, "wb") as fh:
        fh.truncate(MAX_USER_FILE_BYTES + 1)
    return big


def _latin1(tmp_path: Path) -> Path:
    f = tmp_path / "latin1.yaml"
    f.write_bytes("name: caf\xe9\n".encode("latin-1"))
    return f


def _symlink_to_fifo(tmp_path: Path) -> Path:
    link = tmp_path / "link.yaml"
    link.symlink_to(_fifo(tmp_path))
    return link


def _newline_name(tmp_path: Path) -> Path:
    return tmp_path / "evil\nname.yaml"  # does not exist: the message must stay one line


BAD_SOURCES = [
    ("fifo", _fifo, r"is a FIFO \(named pipe\), not a regular file"),
    ("symlink to fifo", _symlink_to_fifo, r"is a FIFO \(named pipe\), not a regular file"),
    ("dev zero", lambda _: Path("/dev/zero"), r"is a character device, not a regular file"),
    ("dev null", lambda _: Path("/dev/null"), r"is a character device, not a regular file"),
    ("too large", _sparse, r"is larger than 16 MiB, the most formtrack reads"),
    ("not utf-8", _latin1, r"is not UTF-8 text"),
    ("newline in name", _newline_name, r"no scenario file or preset named '.*evil\\nname\.yaml'"),
    (
        "proc file",
        lambda _: Path("/proc/self/status"),
        r"/proc/self/status: invalid YAML at line 1",
    ),
]


@pytest.mark.parametrize(
    ("make", "message"), [c[1:] for c in BAD_SOURCES], ids=[c[0] for c in BAD_SOURCES]
)
def test_bad_sources_are_refused_without_hanging(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make: object, message: str
) -> None:
    path = make(tmp_path)  # type: ignore[operator]
    done: list[BaseException] = []

    def attempt() -> None:
        try:
            load_scenario(path)
        except ScenarioError as exc:
            done.append(exc)

    worker = threading.Thread(target=attempt, daemon=True)
    worker.start()
    worker.join(timeout=60)  # a hang fails the test instead of the suite
    assert done, f"loading {path} did not end with a ScenarioError"
    assert len(str(done[0]).splitlines()) == 1
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("formtrack: error: ")


def test_read_user_text_limit_is_a_parameter(tmp_path: Path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text("x" * 1025)
    with pytest.raises(ScenarioError, match=r"calibration file .*: is larger than 1024 bytes"):
        read_user_text(f, "calibration file", 1024)
    assert read_user_text(f, "calibration file", 1025) == "x" * 1025


def test_calibration_files_use_the_same_reader(tmp_path: Path) -> None:
    calib = tmp_path / "calib.yaml"
    calib.write_text(
        "image_points: [[0, 0], [1e2, 0], [1e2, 1e2], [0, 1e2]]\n"
        "world_points: [[0, 0], [1, 0], [1, 1], [0, 1]]\n"
    )
    spec = load_calibration(calib)
    assert spec.image_points[1] == [100.0, 0.0]
    with pytest.raises(ScenarioError, match=r"is a FIFO \(named pipe\), not a regular file"):
        load_calibration(_fifo(tmp_path))
    deep = tmp_path / "deep.yaml"
    deep.write_text("image_points: " + "[" * 3000 + "]" * 3000)
    with pytest.raises(ScenarioError, match="nesting deeper than"):
        load_calibration(deep)


# --- formtrack scenarios --show PATH (item 15) ----------------------------------------------


def test_scenarios_show_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "mine.yaml"
    f.write_text(_with_tau("5e-3"))
    assert main(["scenarios", "--show", str(f)]) == 0
    assert capsys.readouterr().out == _with_tau("5e-3")


@pytest.mark.parametrize(
    ("show", "message"),
    [
        ("missing.yaml", "no scenario file or preset named 'missing.yaml'"),
        ("/dev/zero", "/dev/zero: is a character device, not a regular file"),
        ("/", "/: is a directory, not a scenario file"),
    ],
)
def test_scenarios_show_errors_are_one_line(
    capsys: pytest.CaptureFixture[str], show: str, message: str
) -> None:
    assert main(["scenarios", "--show", show]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert message in captured.err and captured.err.count("\n") == 1


# --- properties (item 3, writing round-trips) -----------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False)
gain = st.floats(min_value=0.05, max_value=20.0, allow_nan=False)
coord = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)
point = st.lists(coord, min_size=2, max_size=2)


@given(x=finite)
def test_any_float_repr_reads_back_as_that_float(x: float) -> None:
    assert load_yaml(f"a: {x!r}\n", "f")["a"] == x
    assert load_yaml(dump_yaml({"a": x}), "f")["a"] == x


@given(text=st.text(max_size=12))
def test_any_string_round_trips(text: str) -> None:
    # e.g. '1e9', '0o7', '.5', 'yes', '~': quoted on the way out, strings on the way back
    assert load_yaml(dump_yaml({"a": text}), "f") == {"a": text}


@st.composite
def scenarios(draw: st.DrawFn) -> dict[str, object]:
    n = draw(st.integers(min_value=2, max_value=6))
    path = draw(st.sampled_from(["circle", "line", "lemniscate", "waypoints", "expression"]))
    paths: dict[str, dict[str, object]] = {
        "circle": {
            "type": "circle",
            "center": draw(point),
            "radius": draw(gain),
            "omega": draw(st.floats(-2, 2)),
            "phase": draw(st.floats(-3, 3)),
        },
        "line": {"type": "line", "start": draw(point), "velocity": draw(point)},
        "lemniscate": {
            "type": "lemniscate",
            "center": draw(point),
            "size": draw(gain),
            "omega": draw(st.floats(0.01, 1)),
        },
        "waypoints": {
            "type": "waypoints",
            "times": [0.0, 1.5, 3.25, 4.0],
            "points": [draw(point) for _ in range(4)],
        },
        "expression": {"type": "expression", "x": "3 + cos(0.2*t)", "y": "1e-1*t"},
    }
    approximate = draw(st.booleans())
    control: dict[str, object] = {
        "law": draw(st.sampled_from(["gamma1", "gamma2"])),
        "velocities": "approximate" if approximate else "exact",
        "k": draw(gain),
        "km": draw(gain),
    }
    if approximate:
        control["tau"] = draw(st.floats(min_value=1e-3, max_value=2.0))
    if draw(st.booleans()):
        robots: dict[str, object] = {"model": "point", "initial": [draw(point) for _ in range(n)]}
    else:
        heading = st.floats(min_value=-3.1, max_value=3.1)
        robots = {
            "model": "unicycle",
            "initial": [[*draw(point), draw(heading)] for _ in range(n)],
            "offset_distance": draw(st.floats(min_value=0.05, max_value=0.5)),
        }
    return {
        "name": draw(st.sampled_from(["p", "1e9", "0o7", "yes", "a b", ".5"])),
        "robots": robots,
        "formation": {"offsets": [draw(point) for _ in range(n - 1)]},
        "path": paths[path],
        "control": control,
        "simulation": {"mode": "continuous", "t_final": 4.0, "output_dt": 0.05},
    }


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=scenarios())
def test_scenario_yaml_round_trip_is_the_identity(data: dict[str, object]) -> None:
    try:
        scenario = parse_scenario(data)
    except ScenarioError:  # a drawn combination the checks refuse (not what this tests)
        return
    text = scenario.to_yaml()
    again = parse_scenario(load_yaml(text, "scenario.yaml"))
    assert again == scenario
    assert again.to_yaml() == text
