"""`formtrack animate`: a run folder becomes a GIF with one frame per time step asked for."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from formtrack.cli import main
from formtrack.plotting.animation import _frames
from formtrack.scenario.presets import preset_path


def _short_run(tmp_path: Path, preset: str) -> Path:
    data = yaml.safe_load(preset_path(preset).read_text())
    data["simulation"]["t_final"] = 2.0
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    assert main(["run", str(f), "--out", str(out), "--no-figures", "--quiet"]) == 0
    return out


@pytest.mark.parametrize("preset", ["paper-exp2-sampled", "paper-fig3b"])
def test_animate_writes_a_gif_with_the_expected_frames(tmp_path: Path, preset: str) -> None:
    run = _short_run(tmp_path, preset)
    assert main(["animate", str(run), "--fps", "5", "--speed", "1", "--quiet"]) == 0
    gif = run / "animation.gif"
    with Image.open(gif) as im:
        assert im.n_frames == 11  # 0, 0.2, ..., 2.0 s of the run
        assert im.size[0] > 300
    assert not list(run.glob(".*partial*"))


def test_animate_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["animate", str(tmp_path)]) == 2
    assert "not a run folder (no trajectory.csv)" in capsys.readouterr().err
    run = _short_run(tmp_path, "paper-fig3a")
    assert main(["animate", str(run), "--out", str(tmp_path / "a.avi")]) == 2
    assert "use a .gif or .mp4 file name" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["animate", str(run), "--speed", "0"])
    assert exc.value.code == 2
    assert "--speed: must be > 0, got 0" in capsys.readouterr().err
    if shutil.which("ffmpeg") is None:
        assert main(["animate", str(run), "--out", str(tmp_path / "a.mp4")]) == 2
        assert "MP4 needs ffmpeg" in capsys.readouterr().err


def test_a_fleet_animates_a_few_robots_and_the_rest_as_dots(tmp_path: Path) -> None:
    data = yaml.safe_load(preset_path("fleet-10k-gamma2").read_text())
    data["robots"]["count"] = 40
    data["robots"]["layout"]["origin"] = [-19.5, 0.0]
    data["simulation"].update(t_final=1.6, output_dt=0.2)
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(data))
    run = tmp_path / "run"
    assert main(["run", str(f), "--out", str(run), "--no-figures", "--quiet"]) == 0
    assert main(["animate", str(run), "--fps", "5", "--speed", "1", "--quiet"]) == 0
    with Image.open(run / "animation.gif") as im:
        assert im.n_frames == 9  # 0, 0.2, ..., 1.6 s


def test_frames_take_the_row_nearest_to_each_frame_time() -> None:
    t = np.array([0.0, 0.1, 0.25, 0.5])
    assert _frames(t, fps=5.0, speed=1.0).tolist() == [0, 2, 3]  # 0, 0.2 -> 0.25, 0.4 -> 0.5
    grid = np.cumsum(np.full(8, 0.2)) - 0.2  # 0 .. 1.4 with rounding in the sums
    assert _frames(grid, fps=5.0, speed=1.0).tolist() == list(range(8))
