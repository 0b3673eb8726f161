"""The animation of a result CSV: frames, timing, geometry, the fallbacks and the CLI's errors."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from twip_fmu.model.physics import TABLE1, wheel_angles
from twip_fmu.report import animate as anim
from twip_fmu.simulate.scenario import SCENARIO_DIR, load_scenario, run_scenario


@pytest.fixture(scope="module")
def tilt_csv(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's tilt test as the FMU computes it: the robot falls forward at about 2.06 s."""
    out = tmp_path_factory.mktemp("tilt")
    run_scenario(load_scenario(SCENARIO_DIR / "positive_tilt.toml"), fmu=fmu_path, out_dir=out)
    return out / "positive_tilt.csv"


def _write(path: Path, columns: dict[str, np.ndarray]) -> Path:
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns)
        writer.writerows(zip(*columns.values(), strict=True))
    return path


def test_gif_plays_in_real_time_and_faster(tilt_csv: Path, tmp_path: Path) -> None:
    rows = anim.read_columns(tilt_csv)
    duration = float(rows["time"][-1] - rows["time"][0])
    for speed in (1.0, 4.0):
        target = tmp_path / f"tilt_{speed:g}.gif"
        written = anim.animate(tilt_csv, target, speed=speed)
        expected = math.floor(duration * anim.DEFAULT_FPS / speed + 1e-9) + 1
        with Image.open(target) as gif:
            assert gif.n_frames == written.frames == expected
            delays = []
            for i in range(gif.n_frames):
                gif.seek(i)
                delays.append(gif.info["duration"])
        # Playing time = result time / speed, to within one frame.
        assert sum(delays) / 1000 == pytest.approx(duration / speed, abs=1 / anim.DEFAULT_FPS)
        assert set(delays) == {1000 / anim.DEFAULT_FPS}


def test_still_shows_the_fall_and_the_lean(tilt_csv: Path, tmp_path: Path) -> None:
    track = anim.load_track(tilt_csv)
    scene = anim.Scene(track, TABLE1, anim.DEFAULT_DPI)
    upright = np.asarray(scene.draw(0.0, 1.0))
    fallen = np.asarray(scene.draw(float(track.time[-1]), 1.0))
    # The "FALLEN" label (its red) appears in the top right corner only once the robot lies down.
    height, width = upright.shape[:2]
    corner = (slice(0, height // 8), slice(width * 3 // 4, width))

    def red(frame: np.ndarray) -> int:
        rgb = frame[corner][..., :3].astype(int)
        return int(np.sum(np.abs(rgb - (0xC0, 0x39, 0x2B)).sum(axis=-1) < 60))

    assert red(upright) == 0 < red(fallen)
    # Leaning forward puts the top of the body ahead of the axle, at axle height once down.
    body = scene.body.get_xy()
    axle = np.array([track.x[-1], TABLE1.R])
    tip = 0.5 * (body[2] + body[3])
    assert tip[0] - axle[0] == pytest.approx(2 * TABLE1.d * math.sin(track.phi[-1]), rel=1e-6)
    assert tip[1] == pytest.approx(TABLE1.R + 2 * TABLE1.d * math.cos(track.phi[-1]), abs=1e-9)
    target = tmp_path / "still.png"
    anim.animate(tilt_csv, target, at=1.0)
    with Image.open(target) as png:
        assert png.size == (int(8.0 * anim.DEFAULT_DPI), int(3.5 * anim.DEFAULT_DPI))


def test_wheel_angle_fallback_is_rolling_without_slip(tilt_csv: Path, tmp_path: Path) -> None:
    cols = anim.read_columns(tilt_csv)
    with_angles = anim.load_track(tilt_csv)
    stripped = {k: v for k, v in cols.items() if k not in ("theta_L", "theta_R", "X", "Y")}
    without = anim.load_track(_write(tmp_path / "stripped.csv", stripped))
    left, right = wheel_angles(TABLE1, 0.37, 0.0)
    assert left == right == pytest.approx(0.37 / TABLE1.R)
    assert np.allclose(without.theta, with_angles.theta, atol=1e-9)
    assert np.allclose(without.X, cols["X"], atol=1e-9)


def test_path_fallback_integrates_the_heading(tmp_path: Path) -> None:
    # A circle of radius v / w driven at speed v and yaw rate w, written without X and Y.
    t = np.linspace(0.0, 2.0, 2001)
    v, w = 0.5, 1.2
    cols = {"time": t, "x": v * t, "psi": w * t, "phi": np.zeros_like(t)}
    track = anim.load_track(_write(tmp_path / "circle.csv", cols))
    assert np.allclose(track.X, v / w * np.sin(w * t), atol=1e-6)
    assert np.allclose(track.Y, v / w * (1 - np.cos(w * t)), atol=1e-6)
    assert not track.fallen.any()


def test_cli_errors_exit_2_and_name_the_problem(
    tilt_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    sweep = _write(tmp_path / "sweep.csv", {"run": np.arange(3.0), "fall_time": np.ones(3)})
    cases = [
        ([str(sweep)], "missing column(s) time, phi, x (or X and Y)"),
        ([str(tilt_csv), "-o", str(tmp_path / "a.avi")], "valid: .gif, .mp4, .png"),
        ([str(tilt_csv), "-o", str(tmp_path / "a.gif"), "--at", "1"], "is not a .png"),
        ([str(tilt_csv), "-o", str(tmp_path / "a.png"), "--at", "9"], "outside the result's time"),
        ([str(tilt_csv), "--speed", "0"], "speed = 0.0 must be a number > 0"),
        ([str(tmp_path / "nothing.csv")], "no such file"),
        ([str(tilt_csv), "-o", str(tmp_path / "no" / "a.gif")], "no such folder"),
    ]
    for argv, message in cases:
        assert anim.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (argv, err)
    monkeypatch.setattr(anim.shutil, "which", lambda _name: None)
    assert anim.main([str(tilt_csv), "-o", str(tmp_path / "a.mp4")]) == 2
    assert "needs ffmpeg" in capsys.readouterr().err
    assert not list(tmp_path.glob("a.*")) and not list(tmp_path.glob(".a*"))


def test_module_entry_point_exits_2_without_traceback(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "twip_fmu.report.animate", str(tmp_path / "missing.csv")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2
    assert "no such file" in done.stderr and "Traceback" not in done.stderr
