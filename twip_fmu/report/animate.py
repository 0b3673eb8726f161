"""Animate a result CSV: the robot from the side and its path from above.

``twip-fmu animate RESULT.csv -o FILE`` (or :func:`animate`) reads any time-series result the
project writes (a scenario's ``out/<name>.csv``, a closed loop's ``out/closed_loop/<name>.csv``)
and draws, frame by frame:

* a **side view** in the plane of the heading: the ground, the wheel at arc length ``x`` turning
  with its rolling angle (the mean of ``theta_L`` and ``theta_R``, or ``x / R`` where the CSV has
  no wheel angles: rolling without slip makes them equal), the body tilted by ``phi`` with its
  centre of gravity at ``d`` from the axle. The view stays put while the robot's travel fits in
  it and follows the robot otherwise; the ground's ticks, 0.1 m apart, show the motion then.
* a **top view**: the whole path of the axle centre ``(X, Y)`` faint, the part travelled so far
  solid, the axle and wheels across the heading ``psi`` and an arrow along it, and the ground
  projection of the centre of gravity (ahead of the axle when the robot leans forward).

Time runs at real time by default (``speed`` 2 plays twice as fast); frames are sampled from the
result by linear interpolation, except ``fallen``, which is held from the row it becomes true.
The output format follows the file's suffix: ``.gif`` (Pillow), ``.mp4`` (H.264 through
``ffmpeg``, which must be on the PATH), ``.png`` (one frame, at ``at`` seconds: a still for a
page). Frames are rendered by blitting onto matplotlib's Agg canvas and handed to the writer as
pixels; matplotlib's own animation writers redraw the whole figure for every frame, about five
times slower. The default 25 frames per second is exact in a GIF,
whose frame delays are whole hundredths of a second (30 fps would play 10 % fast).

The geometry (``R``, ``L``, ``d``) is the paper's Table 1 unless a parameter set is given; a
result CSV does not record its parameters.
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from twip_fmu.io.options import add_params_option
from twip_fmu.model.physics import TABLE1, Parameters
from twip_fmu.report.command import add_out_file, command_main, fail, wrote

PROG = "twip-fmu animate"
FORMATS = (".gif", ".mp4", ".png")
DEFAULT_FPS = 25
DEFAULT_DPI = 80
#: Width [m] of the side view; a robot whose travel does not fit is followed instead.
SIDE_WINDOW = 1.4
#: Columns a result must have; the others have a fallback (see :func:`load_track`).
REQUIRED = ("time", "phi")


class AnimationError(ValueError):
    """A result that cannot be animated, or a bad option; the message names the item."""


@dataclass(frozen=True)
class Track:
    """The motion to draw, one value per result row (SI units, angles in rad)."""

    time: np.ndarray
    x: np.ndarray
    phi: np.ndarray
    psi: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    theta: np.ndarray
    fallen: np.ndarray
    #: Further values printed on each frame when the result has them (torques), by label.
    extra: Mapping[str, np.ndarray]

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    def at(self, t: float) -> dict[str, float]:
        """The values at time ``t``, interpolated between rows; ``fallen`` held."""
        values = {
            name: float(np.interp(t, self.time, getattr(self, name)))
            for name in ("x", "phi", "psi", "X", "Y", "theta")
        }
        row = max(int(np.searchsorted(self.time, t, side="right")) - 1, 0)
        values["fallen"] = float(self.fallen[row])
        for label, column in self.extra.items():
            values[label] = float(np.interp(t, self.time, column))
        return values


def read_columns(path: Path) -> dict[str, np.ndarray]:
    """A result CSV as columns of floats (the header's quotes removed)."""
    try:
        with path.open(newline="", encoding="utf-8") as file:
            header = [name.strip() for name in next(csv.reader(file), [])]
            # NumPy's parser: about ten times faster than float() per cell on a 2500-row result.
            with warnings.catch_warnings():
                # An empty body is reported below, as a user error, not as NumPy's warning.
                warnings.simplefilter("ignore", UserWarning)
                data = np.loadtxt(file, delimiter=",", ndmin=2, dtype=float)
    except FileNotFoundError:
        raise AnimationError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise AnimationError(f"{path}: cannot be read ({error})") from None
    except ValueError as error:
        raise AnimationError(
            f"{path}: not a table of numbers with the header's columns ({error}); a sweep's "
            "table has one row per run, not a time series: re-run that case as a scenario"
        ) from None
    if not header or data.shape[0] < 1:
        raise AnimationError(f"{path}: needs a header row and at least one data row")
    if data.shape[1] != len(header):
        raise AnimationError(f"{path}: rows do not all have the header's {len(header)} cells")
    return {name: data[:, i] for i, name in enumerate(header)}


def load_track(path: str | Path, params: Parameters = TABLE1) -> Track:
    """Read a result CSV into a :class:`Track`.

    Needs ``time`` and ``phi``, and ``x`` or both ``X`` and ``Y``. Missing ``psi`` is 0; missing
    ``X``, ``Y`` are the straight path ``x`` along the initial heading; missing wheel angles are
    ``x / R``; missing ``fallen`` is ``|phi| >= pi/2``.
    """
    path = Path(path)
    cols = read_columns(path)
    present = ", ".join(cols)
    missing = [name for name in REQUIRED if name not in cols]
    if "x" not in cols and not {"X", "Y"} <= cols.keys():
        missing.append("x (or X and Y)")
    if missing:
        raise AnimationError(
            f"{path}: missing column(s) {', '.join(missing)}; it has: {present}. A scenario's or "
            "a closed loop's result CSV has them"
        )
    time = cols["time"]
    if time.size < 2 or not np.all(np.diff(time) > 0):
        raise AnimationError(f"{path}: 'time' must increase from row to row, over two rows or more")
    for name, column in cols.items():
        if not np.all(np.isfinite(column)):
            raise AnimationError(f"{path}: column {name!r} has a value that is not finite")
    zeros = np.zeros_like(time)
    psi = cols.get("psi", zeros)
    if "x" in cols:
        x = cols["x"]
    else:
        x = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(cols["X"]), np.diff(cols["Y"])))))
    if {"X", "Y"} <= cols.keys():
        X, Y = cols["X"], cols["Y"]
    else:
        # Without the ground position, integrate X_dot = x_dot cos(psi), Y_dot = x_dot sin(psi)
        # on the rows (the physics module's kinematics), from the arc length's increments.
        dx = np.diff(x)
        mid = 0.5 * (psi[1:] + psi[:-1])
        X = np.concatenate(([0.0], np.cumsum(dx * np.cos(mid))))
        Y = np.concatenate(([0.0], np.cumsum(dx * np.sin(mid))))
    if "theta_L" in cols and "theta_R" in cols:
        theta = 0.5 * (cols["theta_L"] + cols["theta_R"])
    else:
        theta = x / params.R
    fallen = cols["fallen"] if "fallen" in cols else (np.abs(cols["phi"]) >= math.pi / 2 - 1e-9)
    extra = {
        label: cols[name]
        for name, label in (("tau_L", "tau_L"), ("tau_R", "tau_R"))
        if name in cols
    }
    return Track(time, x, cols["phi"], psi, X, Y, theta, fallen.astype(float), extra)


def frame_times(track: Track, speed: float, fps: float) -> np.ndarray:
    """Result times shown on each frame: ``speed`` result seconds per wall second."""
    count = math.floor(track.duration * fps / speed + 1e-9) + 1
    return track.time[0] + np.arange(count) * (speed / fps)


class Scene:
    """The figure and the artists a frame moves.

    Everything that stays is drawn once; each frame restores that background and draws only
    the moving artists (blitting): a full matplotlib redraw, ticks and text included, costs
    about ten times as much per frame. When the side view follows the robot it is drawn in
    coordinates relative to the robot, so that its axes stay fixed and the ground ticks move.
    """

    def __init__(self, track: Track, params: Parameters, dpi: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle, Polygon

        self.track, self.p = track, params
        p = params
        self.fig = Figure(figsize=(8.0, 3.5), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        grid = self.fig.add_gridspec(
            1, 2, width_ratios=(1.5, 1.0), left=0.05, right=0.98, bottom=0.14, top=0.80, wspace=0.2
        )
        self.side = self.fig.add_subplot(grid[0])
        self.top = self.fig.add_subplot(grid[1])
        self.side.set_aspect("equal")
        self.side.set_ylim(-0.06, 2.0 * p.d + p.R + 0.12)
        self.side.set_yticks([])
        span = float(track.x.max() - track.x.min())
        self.follow = span + 2.0 * (2.0 * p.d + p.R) > SIDE_WINDOW
        if self.follow:
            self.side.set_xlim(-SIDE_WINDOW / 2, SIDE_WINDOW / 2)
            self.side.set_xticks([])
            self.side.set_xlabel("along the heading; the view follows the robot (ticks 0.1 m)")
        else:
            centre = 0.5 * float(track.x.max() + track.x.min())
            self.side.set_xlim(centre - SIDE_WINDOW / 2, centre + SIDE_WINDOW / 2)
            self.side.set_xlabel("x, along the heading [m]")
        self.side.set_title("side view", fontsize=9)
        self.side.axhline(0.0, color="0.3", lw=1.2)
        self.ticks = LineCollection([], colors="0.55", linewidths=0.8)
        self.side.add_collection(self.ticks)
        # The body: a slab of width 0.6 R from the axle up to twice the CoG distance.
        self.body = Polygon(np.zeros((4, 2)), closed=True, fc="#4a7ab5", ec="#1f3f66", lw=1.0)
        self.side.add_patch(self.body)
        self.wheel = Circle((0.0, p.R), p.R, fc="0.85", ec="0.15", lw=1.5)
        self.side.add_patch(self.wheel)
        self.spokes = self.side.plot([], [], color="0.15", lw=1.2)[0]
        self.cog = self.side.plot([], [], "o", color="#f2c14e", mec="k", ms=5)[0]

        X, Y = track.X, track.Y
        reach = p.L + p.R + 0.1
        cx, cy = 0.5 * float(X.max() + X.min()), 0.5 * float(Y.max() + Y.min())
        half = max(0.5 * float(X.max() - X.min()), 0.5 * float(Y.max() - Y.min()), 0.3) + reach
        # The heading arrow: longer than the axle, and visible however large the path is.
        self.arrow_length = max(1.5 * p.L, 0.3 * half)
        self.top.set_aspect("equal")
        self.top.set_xlim(cx - half, cx + half)
        self.top.set_ylim(cy - half, cy + half)
        self.top.set_xlabel("X [m]")
        self.top.set_ylabel("Y [m]", labelpad=1)
        self.top.set_title("top view: path of the axle centre", fontsize=9)
        self.top.grid(True, lw=0.4, color="0.85")
        self.top.plot(X, Y, color="0.8", lw=1.0)
        self.path = self.top.plot([], [], color="#c0392b", lw=1.6)[0]
        self.axle = self.top.plot([], [], color="0.2", lw=1.5)[0]
        self.wheels = self.top.plot([], [], color="0.1", lw=4.0, solid_capstyle="butt")[0]
        self.arrow = Polygon(np.zeros((7, 2)), closed=True, fc="#1f3f66", ec="none")
        self.top.add_patch(self.arrow)
        self.ground_cog = self.top.plot([], [], "o", color="#f2c14e", mec="k", ms=4)[0]
        # The path drawn so far, from at most about 1000 rows: a finer line looks the same.
        self.path_rows = np.arange(0, len(track.time), max(1, len(track.time) // 1000))
        self.fonts = _fonts(dpi)
        self.moving = (
            self.ticks,
            self.body,
            self.wheel,
            self.spokes,
            self.cog,
            self.path,
            self.axle,
            self.wheels,
            self.arrow,
            self.ground_cog,
        )
        for artist in self.moving:
            artist.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def draw(self, t: float, speed: float) -> Image.Image:
        """The frame at result time ``t``, as an RGB image."""
        v = self.track.at(t)
        p = self.p
        x, phi, psi = v["x"], v["phi"], v["psi"]
        shift = x if self.follow else 0.0
        first = math.floor((x - SIDE_WINDOW) / 0.1)
        marks = (np.arange(first, first + int(2 * SIDE_WINDOW / 0.1) + 2) * 0.1) - shift
        self.ticks.set_segments([((m, -0.04), (m, 0.0)) for m in marks])
        up = np.array([math.sin(phi), math.cos(phi)])
        across = np.array([math.cos(phi), -math.sin(phi)]) * (0.3 * p.R)
        axle = np.array([x - shift, p.R])
        tip = axle + 2.0 * p.d * up
        self.body.set_xy(np.array([axle - across, axle + across, tip + across, tip - across]))
        cog = axle + p.d * up
        self.cog.set_data([cog[0]], [cog[1]])
        self.wheel.set_center((float(axle[0]), p.R))
        # Rolling forward (+x, to the right) turns the wheel clockwise in this view.
        xs: list[float] = []
        ys: list[float] = []
        for k in range(3):
            a = -v["theta"] + k * math.pi / 3
            dx, dy = p.R * math.cos(a), p.R * math.sin(a)
            xs += [axle[0] - dx, axle[0] + dx, math.nan]
            ys += [p.R - dy, p.R + dy, math.nan]
        self.spokes.set_data(xs, ys)

        X, Y = v["X"], v["Y"]
        rows = self.path_rows[self.track.time[self.path_rows] <= t]
        self.path.set_data(np.append(self.track.X[rows], X), np.append(self.track.Y[rows], Y))
        centre = np.array([X, Y])
        ahead = np.array([math.cos(psi), math.sin(psi)])
        left = np.array([-math.sin(psi), math.cos(psi)])
        ends = [centre + s * p.L * left for s in (-1.0, 1.0)]
        self.axle.set_data([ends[0][0], ends[1][0]], [ends[0][1], ends[1][1]])
        wx: list[float] = []
        wy: list[float] = []
        for end in ends:
            back, front = end - p.R * ahead, end + p.R * ahead
            wx += [back[0], front[0], math.nan]
            wy += [back[1], front[1], math.nan]
        self.wheels.set_data(wx, wy)
        self.arrow.set_xy(_arrow(centre, ahead, left, self.arrow_length))
        g = centre + p.d * math.sin(phi) * ahead
        self.ground_cog.set_data([g[0]], [g[1]])

        self.canvas.restore_region(self.background)
        for artist in self.moving:
            self.fig.draw_artist(artist)
        frame = Image.frombuffer("RGBA", self.canvas.get_width_height(),
                                 self.canvas.buffer_rgba()).convert("RGB")  # fmt: skip
        # The changing text is drawn by Pillow: matplotlib renders every glyph anew each frame,
        # which was a third of the time a frame took.
        pace = "" if math.isclose(speed, 1.0) else f"   (x{speed:g})"
        width, height = frame.size
        pen = ImageDraw.Draw(frame)
        pen.text((0.05 * width, 0.045 * height), f"t = {t:6.3f} s{pace}", fill=(0, 0, 0),
                 font=self.fonts["label"])  # fmt: skip
        values = (
            f"phi {math.degrees(phi):+6.1f}\u00b0  psi {math.degrees(psi):+6.1f}\u00b0  "
            f"x {x:+7.3f} m"
        )
        if self.track.extra:
            values += "  " + "  ".join(f"{k} {v[k]:+6.2f}" for k in self.track.extra) + " N.m"
        pen.text((0.05 * width, 0.11 * height), values, fill=(64, 64, 64),
                 font=self.fonts["values"])  # fmt: skip
        if v["fallen"] > 0.5:
            pen.text((0.98 * width, 0.045 * height), "FALLEN", fill=(0xC0, 0x39, 0x2B),
                     font=self.fonts["status"], anchor="ra")  # fmt: skip
        return frame


def _fonts(dpi: int) -> dict[str, ImageFont.FreeTypeFont]:
    """matplotlib's own DejaVu fonts, sized in points at ``dpi`` as its text would be."""
    from matplotlib.font_manager import FontProperties, findfont

    def font(size: float, family: str, weight: str | None = None) -> ImageFont.FreeTypeFont:
        properties = FontProperties(family=family, weight=weight)
        return ImageFont.truetype(findfont(properties), round(size * dpi / 72))

    return {
        "label": font(10, family="DejaVu Sans Mono"),
        "values": font(9, family="DejaVu Sans Mono"),
        "status": font(11, family="DejaVu Sans", weight="bold"),
    }


def _arrow(start: np.ndarray, ahead: np.ndarray, left: np.ndarray, length: float) -> np.ndarray:
    """Outline of an arrow from ``start`` along ``ahead``: a shaft and a head."""
    shaft, half, head = 0.02 * length, 0.08 * length, 0.17 * length
    neck = start + (length - head) * ahead
    return np.array(
        [
            start - shaft * left,
            neck - shaft * left,
            neck - half * left,
            start + length * ahead,
            neck + half * left,
            neck + shaft * left,
            start + shaft * left,
        ]
    )


@dataclass(frozen=True)
class Written:
    """What :func:`animate` wrote."""

    path: Path
    frames: int
    seconds: float  # playing time

    @property
    def size(self) -> int:
        return self.path.stat().st_size


def animate(
    result: str | Path,
    target: str | Path,
    *,
    params: Parameters = TABLE1,
    speed: float = 1.0,
    fps: float = DEFAULT_FPS,
    dpi: int = DEFAULT_DPI,
    at: float | None = None,
) -> Written:
    """Write the animation of the result CSV ``result`` to ``target`` (format by its suffix).

    ``at`` is the result time of a ``.png`` still (default: the last row); it is an error for
    the other formats.
    """
    target = Path(target)
    suffix = target.suffix.lower()
    if suffix not in FORMATS:
        raise AnimationError(
            f"{target}: unknown format {suffix or '(no suffix)'!r}; valid: {', '.join(FORMATS)}"
        )
    if not (math.isfinite(speed) and speed > 0):
        raise AnimationError(f"speed = {speed!r} must be a number > 0 (1 is real time)")
    if not (math.isfinite(fps) and 0 < fps <= 100):
        raise AnimationError(f"fps = {fps!r} must be in 0 < fps <= 100")
    if at is not None and suffix != ".png":
        raise AnimationError(f"--at gives the time of a still; {target} is not a .png")
    ffmpeg = shutil.which("ffmpeg")
    if suffix == ".mp4" and ffmpeg is None:
        raise AnimationError(
            f"{target}: writing MP4 needs ffmpeg on the PATH "
            "(apt-get install ffmpeg); a .gif needs nothing more"
        )
    track = load_track(result, params)
    if at is not None and not track.time[0] <= at <= track.time[-1]:
        raise AnimationError(
            f"--at {at:g} is outside the result's time, {track.time[0]:g} to {track.time[-1]:g} s"
        )
    if not target.parent.is_dir():
        raise AnimationError(f"{target.parent}: no such folder for the output")

    scene = Scene(track, params, dpi)
    if suffix == ".png":
        still = scene.draw(float(track.time[-1]) if at is None else at, 1.0)
        still.save(target, optimize=True)
        return Written(target, 1, 0.0)
    times = frame_times(track, speed, fps)
    # Written beside the target and renamed at the end: a stopped run leaves no half file.
    partial = target.with_name(f".{target.name}.partial{suffix}")
    try:
        if suffix == ".gif":
            _write_gif(scene, times, speed, fps, partial)
        else:
            assert ffmpeg is not None
            _write_mp4(scene, times, speed, fps, partial, ffmpeg)
        partial.replace(target)
    finally:
        partial.unlink(missing_ok=True)
    return Written(target, len(times), len(times) / fps)


def _write_gif(scene: Scene, times: np.ndarray, speed: float, fps: float, path: Path) -> None:
    """Pillow's GIF writer; one palette for all frames, no dithering: the picture is flat
    colours, and unchanged pixels stay identical, which GIF's frame differences then leave out."""

    frames = [scene.draw(float(t), speed) for t in times]
    # The palette is made from the first, middle and last frames together: colours that appear
    # only later (the travelled path, the FALLEN label) must be in it.
    picks = [frames[0], frames[len(frames) // 2], frames[-1]]
    sample = Image.new("RGB", (picks[0].width, picks[0].height * len(picks)))
    for i, frame in enumerate(picks):
        sample.paste(frame, (0, i * frame.height))
    colours = sample.quantize(colors=128, dither=Image.Dither.NONE)
    palette = [f.quantize(palette=colours, dither=Image.Dither.NONE) for f in frames]
    first = palette[0]
    first.save(
        path,
        format="GIF",
        save_all=True,
        append_images=palette[1:],
        duration=round(1000 / fps),
        loop=0,
        optimize=False,
        disposal=1,
    )


def _write_mp4(
    scene: Scene, times: np.ndarray, speed: float, fps: float, path: Path, ffmpeg: str
) -> None:
    """Raw RGBA frames piped into ffmpeg (H.264, yuv420p: what browsers and players accept)."""
    import subprocess

    width, height = scene.draw(float(times[0]), speed).size
    command = [
        ffmpeg,
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{width}x{height}",
        "-r",
        f"{fps:g}",
        "-i",
        "-",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        "-pix_fmt",
        "yuv420p",
        "-vcodec",
        "libx264",
        "-f",
        "mp4",
        str(path),
    ]
    with subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        assert proc.stdin is not None
        for t in times:
            proc.stdin.write(scene.draw(float(t), speed).tobytes())
        _, errors = proc.communicate()
    if proc.returncode != 0:
        why = errors.decode(errors="replace")
        raise AnimationError(f"ffmpeg failed ({proc.returncode}): {why}")


def parameters_for(path: str | Path | None) -> Parameters:
    """Table 1, or Table 1 changed by the SSP parameter set at ``path``."""
    if path is None:
        return TABLE1
    from twip_fmu.io.ssv import SsvError, parameters_from_values, read_ssv

    try:
        return parameters_from_values(read_ssv(path))
    except (SsvError, OSError) as error:
        raise AnimationError(f"--params {path}: {error}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``twip-fmu animate`` (for the CLI's sub-parser)."""
    parser.add_argument(
        "result", type=Path, metavar="RESULT.csv", help="a scenario's or closed loop's result CSV"
    )
    add_out_file(
        parser, "output file: .gif, .mp4 (needs ffmpeg) or .png (one frame); default RESULT.gif"
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="result seconds per second of playing time (default 1: real time)",
    )
    parser.add_argument(
        "--fps", type=float, default=DEFAULT_FPS, help=f"frames per second (default {DEFAULT_FPS})"
    )
    parser.add_argument(
        "--dpi",
        type=int,
        default=DEFAULT_DPI,
        help=f"pixels per inch of the 8 x 3.5 in frame (default {DEFAULT_DPI})",
    )
    parser.add_argument(
        "--at",
        type=float,
        default=None,
        metavar="T",
        help="for a .png: the result time of the still [s] (default: the end)",
    )
    add_params_option(parser, "SSP parameter set for the geometry (R, L, d); default Table 1")


def run(args: argparse.Namespace) -> int:
    """Run ``twip-fmu animate`` on parsed arguments; a user error prints and returns 2."""
    target = args.out if args.out is not None else args.result.with_suffix(".gif")
    if not 10 <= args.dpi <= 400:
        return fail(PROG, f"--dpi {args.dpi} must be in 10 to 400")
    try:
        written = animate(
            args.result,
            target,
            params=parameters_for(args.params),
            speed=args.speed,
            fps=args.fps,
            dpi=args.dpi,
            at=args.at,
        )
    except AnimationError as error:
        return fail(PROG, error)
    what = "a still" if written.frames == 1 else f"{written.frames} frames, {written.seconds:.2f} s"
    return wrote(written.path, written.size, what)


main = command_main(PROG, __doc__, add_arguments, run)


if __name__ == "__main__":
    sys.exit(main())
