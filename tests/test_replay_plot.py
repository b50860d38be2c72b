"""`planner replay --plot`: the site map of a logged flight, whole or up to one generation."""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def logged(tmp_path_factory) -> Path:
    from test_log_files import write_simulated_log

    path = tmp_path_factory.mktemp("plot") / "sim.mcap"
    write_simulated_log(path, seed=3)
    return path


def _planner(*args: str) -> subprocess.CompletedProcess[str]:
    """The command line in this process (matplotlib is imported once for the module, not per call);
    ``planner`` as a separate program is run by the tests without matplotlib below and elsewhere."""
    from planner.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code if isinstance(exc.code, int) else 2
    return subprocess.CompletedProcess(["planner", *args], code, out.getvalue(), err.getvalue())


def test_plot_png_of_the_whole_flight_and_svg_at_one_generation(logged, tmp_path):
    png = tmp_path / "map.png"
    run = _planner("replay", str(logged), "--plot", str(png))
    assert run.returncode == 0, run.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "plot" in run.stdout
    svg = tmp_path / "gen3.svg"
    run = _planner("replay", str(logged), "--plot", str(svg), "--at", "3")
    assert run.returncode == 0, run.stderr
    text = svg.read_text()
    assert text.lstrip().startswith("<?xml") and "generation 3" in text


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--plot", "map.gif"], "must be one of .png, .svg, .pdf"),
        (["--plot", "map.png", "--at", "100000"], "the log holds generations 0 to"),
        (["--at", "3"], "--at needs --plot or --animate"),
        (["--plot", "map.png", "--at", "-1"], "must be at least 0"),
    ],
)
def test_bad_plot_arguments_are_one_line_and_exit_2(logged, tmp_path, extra, message):
    extra = [str(tmp_path / e) if e.startswith("map.") else e for e in extra]
    run = _planner("replay", str(logged), *extra)
    assert run.returncode == 2 and message in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


# --- what the picture shows, read back from the pixels -------------------------------------------------


def _rgb(colour: str) -> np.ndarray:
    from matplotlib.colors import to_rgb

    return np.array(to_rgb(colour))


def _is(pixels: np.ndarray, colour: str, tol: float = 0.06) -> np.ndarray:
    """Which pixels (..., 3 or 4, floats 0-1) are ``colour``."""
    return np.abs(pixels[..., :3] - _rgb(colour)).max(axis=-1) <= tol


def _marks(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The logged true sources (from the mission's plume) and the last generation's declared sources."""
    from planner.log.reader import read_log
    from planner.log.replay import logged_mission
    from planner.world.build import mean_plume

    log = read_log(path)
    true = mean_plume(logged_mission(log).simulation).sources_xy
    declared = np.array([[s["x"], s["y"]] for s in log.generations[-1].declared_sources])
    return np.asarray(true, dtype=float), declared


def _tracks_near(path: Path, drawn, point: tuple[float, float], within_px: float) -> bool:
    """Whether a logged leg of some vehicle passes within ``within_px`` pixels of ``point``."""
    from planner.log.reader import read_log

    target = np.array(drawn.pixel(*point), dtype=float)
    last: dict[int, np.ndarray] = {}
    for g in read_log(path).generations:
        for rid, p in zip(g.reported_ids, g.positions, strict=True):
            here = np.array(drawn.pixel(*p), dtype=float)
            if rid in last:
                a, b = last[rid], here
                t = np.clip(np.dot(target - a, b - a) / max(np.dot(b - a, b - a), 1e-9), 0.0, 1.0)
                if np.linalg.norm(a + t * (b - a) - target) <= within_px:
                    return True
            last[rid] = here
    return False


@pytest.fixture(scope="module")
def whole_flight(logged, tmp_path_factory):
    """The map of the whole flight with every track (trail 0): the tracks cross the sources."""
    from planner.log.plot import plot_log
    from planner.log.reader import read_log

    png = tmp_path_factory.mktemp("whole") / "map.png"
    drawn = plot_log(read_log(logged), png, trail=0)
    return png, drawn


def test_the_sources_are_drawn_over_the_tracks_that_cross_them(logged, whole_flight):
    import matplotlib.image as mpimg

    from planner.log.plot import DECLARED_COLOUR, TRACK_COLOUR, TRUE_COLOUR

    png, drawn = whole_flight
    image = mpimg.imread(png)
    assert image.shape[:2] == (drawn.size_px[1], drawn.size_px[0]) and png.stat().st_size > 50_000
    true, declared = _marks(logged)
    assert len(true) == 2 and len(declared) == 2
    crossed = 0
    for x, y in true:
        row, col = drawn.pixel(x, y)
        centre = image[row - 1 : row + 2, col - 1 : col + 2]
        assert _is(centre, TRUE_COLOUR).all(), f"true source ({x:.1f}, {y:.1f}) at pixel {row, col}"
        crossed += _tracks_near(logged, drawn, (x, y), 2.0)
    for x, y in declared:
        row, col = drawn.pixel(x, y)
        centre = image[row - 1 : row + 2, col - 1 : col + 2]
        assert (_is(centre, TRUE_COLOUR) | _is(centre, DECLARED_COLOUR)).all(), f"declared ({x:.1f}, {y:.1f})"
        around = image[row - 15 : row + 16, col - 15 : col + 16]
        assert _is(around, DECLARED_COLOUR).sum() > 40  # the X shows around a true source's star
        crossed += _tracks_near(logged, drawn, (x, y), 2.0)
    assert crossed, "no track crosses a source: the test could not see a track drawn over one"
    assert _is(image, TRACK_COLOUR, 0.1).sum() > 500  # the tracks are there, under the marks


def test_the_legend_title_and_colour_bar_overlap_nothing(whole_flight):
    import matplotlib.image as mpimg

    from planner.log.plot import DECLARED_COLOUR, TERRITORY_COLOUR, TRUE_COLOUR

    png, drawn = whole_flight
    assert drawn.legend == (
        "track (older: fainter)",
        "vehicle now",
        "territory",
        "declared source",
        "true source",
    )
    boxes = drawn.boxes
    assert set(boxes) == {"map", "map with its labels", "legend", "title", "colour bar"}
    width, height = drawn.size_px
    names = sorted(boxes)
    for name in names:
        x0, y0, x1, y1 = boxes[name]
        assert 0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height, name
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if {a, b} == {"map", "map with its labels"}:
                continue
            (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = boxes[a], boxes[b]
            assert ax1 <= bx0 or bx1 <= ax0 or ay1 <= by0 or by1 <= ay0, f"{a} overlaps {b}"
    image = mpimg.imread(png)
    x0, y0, x1, y1 = (int(v) for v in boxes["legend"])
    legend = image[height - y1 : height - y0, x0:x1]  # the legend's keys are in its box
    for colour in (TRUE_COLOUR, DECLARED_COLOUR, TERRITORY_COLOUR):
        assert _is(legend, colour).sum() > 10, colour


def test_the_default_map_draws_only_the_last_generations_of_track(logged, whole_flight, tmp_path):
    import matplotlib.image as mpimg

    from planner.log.plot import DEFAULT_TRAIL, TRACK_COLOUR, plot_log
    from planner.log.reader import read_log

    recent = plot_log(read_log(logged), tmp_path / "recent.png")
    assert recent.legend[0] == f"track, last {DEFAULT_TRAIL} generations (older: fainter)"

    def track_pixels(png: Path, drawn) -> int:
        x0, y0, x1, y1 = (int(v) for v in drawn.boxes["map"])
        h = drawn.size_px[1]
        return int(_is(mpimg.imread(png)[h - y1 : h - y0, x0:x1], TRACK_COLOUR, 0.25).sum())

    assert 0 < track_pixels(tmp_path / "recent.png", recent) < track_pixels(*whole_flight) / 2


def test_animate_gif_has_one_frame_per_generation_each_different(logged, tmp_path):
    from PIL import Image, ImageChops

    from planner.log.plot import TRUE_COLOUR

    gif = tmp_path / "flight.gif"
    run = _planner("replay", str(logged), "--animate", str(gif), "--at", "6", "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["animate"] == {"path": str(gif), "generation": 6, "frames": 7}
    assert gif.stat().st_size > 10_000
    with Image.open(gif) as movie:
        assert movie.n_frames == 7
        frames = []
        for i in range(movie.n_frames):
            movie.seek(i)
            frames.append(movie.convert("RGB"))
    width, height = frames[0].size
    below_title = (0, height // 8, width, height)
    for before, after in itertools.pairwise(frames):  # the map itself changes, not only the title
        assert ImageChops.difference(before.crop(below_title), after.crop(below_title)).getbbox() is not None
    last = np.asarray(frames[-1], dtype=float) / 255
    assert _is(last, TRUE_COLOUR).sum() > 30  # one palette for all frames keeps the stars red


def test_a_long_flight_is_sampled_to_at_most_max_frames(logged, tmp_path):
    from PIL import Image

    from planner.log.animate import animate_log, frame_indices
    from planner.log.reader import read_log

    log = read_log(logged)
    assert frame_indices(5, 200) == [0, 1, 2, 3, 4]
    picked = frame_indices(1001, 200)
    assert len(picked) == 200 and picked[0] == 0 and picked[-1] == 1000 and picked == sorted(set(picked))
    movie = animate_log(log, tmp_path / "short.gif", max_frames=4)
    assert movie.frames == 4 and movie.generation == log.generations[-1].generation
    with Image.open(tmp_path / "short.gif") as gif:
        assert gif.n_frames == 4


def test_mp4_needs_ffmpeg_or_is_written(logged, tmp_path):
    from matplotlib import animation

    mp4 = tmp_path / "flight.mp4"
    run = _planner("replay", str(logged), "--animate", str(mp4), "--at", "3")
    if animation.writers.is_available("ffmpeg"):
        assert run.returncode == 0 and mp4.stat().st_size > 10_000, run.stderr
    else:
        assert run.returncode == 2 and not mp4.exists()
        assert run.stderr.strip() == (
            f"planner replay: error: {mp4}: mp4 needs ffmpeg, which is not installed (on PATH); "
            ".gif works without it"
        )


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--animate", "map.png"], "the animation must be one of .gif, .mp4"),
        (["--animate", "nodir/map.gif"], "cannot write the animation: no directory"),
        (["--plot", "nodir/map.png"], "cannot write the plot: no directory"),
        (["--plot", "."], "the plot must be one of"),
        (["--trail", "3"], "--trail needs --plot or --animate"),
        (["--plot", "map.png", "--trail", "-1"], "must be at least 0"),
        (["--animate", "map.gif", "--at", "100000"], "the log holds generations 0 to"),
    ],
)
def test_bad_animate_arguments_are_one_line_and_exit_2(logged, tmp_path, extra, message):
    extra = [str(tmp_path / e) if e.startswith(("map.", "nodir")) else e for e in extra]
    run = _planner("replay", str(logged), *extra)
    assert run.returncode == 2 and message in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_a_log_without_generations_cannot_be_plotted_or_animated(tmp_path):
    from planner.log import MissionLog
    from planner.log import records as r
    from planner.mission import load_mission

    site = ROOT / "tests" / "data" / "gs-two-sources.toml"
    path = tmp_path / "empty.mcap"
    info = r.RunInfo(1, (1,), "test", str(site), "2026-01-01T00:00:00Z")
    with MissionLog(path, load_mission(site), site.read_text(), info) as log:
        log.result({"stopped_by": "interrupted", "generations": 0})
    for flag, out in (("--plot", "map.png"), ("--animate", "map.gif")):
        run = _planner("replay", str(path), flag, str(tmp_path / out))
        assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
        assert run.stderr.strip() == f"planner replay: error: {path}: the log holds no generation to plot"


def test_without_matplotlib_the_command_says_how_to_install_it(logged, tmp_path):
    for flag, out in (("--plot", "map.png"), ("--animate", "map.gif")):
        argv = ["replay", str(logged), flag, str(tmp_path / out)]
        code = (
            "import sys; sys.modules['matplotlib'] = None; from planner.cli import main; "
            f"sys.exit(main({argv!r}))"
        )
        run = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT
        )
        assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
        assert run.stderr.strip() == (
            "planner replay: error: plots need matplotlib: pip install 'odour-planner[plots]'"
        )


def test_adding_tracks_never_changes_a_mark_pixel(logged, whole_flight, tmp_path):
    """Every pixel of a territory, declared or true source stays its colour when all tracks are drawn."""
    import matplotlib.image as mpimg

    from planner.log.plot import DECLARED_COLOUR, TERRITORY_COLOUR, TRUE_COLOUR, plot_log
    from planner.log.reader import read_log

    all_png, all_tracks = whole_flight
    few_png = tmp_path / "few.png"
    few_tracks = plot_log(read_log(logged), few_png, trail=1)
    assert few_tracks.data_to_display == all_tracks.data_to_display  # the same map, pixel for pixel
    few, full = mpimg.imread(few_png), mpimg.imread(all_png)
    x0, y0, x1, y1 = (int(v) for v in all_tracks.boxes["map"])
    h = all_tracks.size_px[1]
    few, full = few[h - y1 : h - y0, x0:x1], full[h - y1 : h - y0, x0:x1]
    added = np.abs(few - full).max(axis=-1) > 0.02  # where the older tracks were drawn
    for colour in (TRUE_COLOUR, DECLARED_COLOUR, TERRITORY_COLOUR):
        mark = _is(few, colour)
        assert mark.sum() > 100, colour
        near = np.zeros_like(mark)  # pixels within 3 of the mark: tracks added there would cross it
        for dy in range(-3, 4):
            for dx in range(-3, 4):
                near |= np.roll(mark, (dy, dx), axis=(0, 1))
        assert (added & near & ~mark).sum() > 20, f"no track added next to {colour}: the test proves nothing"
        kept = _is(full, colour)[mark]
        assert kept.all(), f"{(~kept).sum()} of {mark.sum()} {colour} pixels covered by tracks"


def test_a_trail_is_the_whole_flights_legs_younger_than_it(logged):
    from planner.log.plot import track_segments
    from planner.log.reader import read_log

    gens = read_log(logged).generations
    for upto in (0, 1, 7, len(gens) - 1):
        every, age = track_segments(gens, upto, 0)
        assert len(every) == sum(len(g.positions) for g in gens[1 : upto + 1])  # no vehicle was lost
        for trail in (1, 3, 5):
            legs, ages = track_segments(gens, upto, trail)
            young = age < trail
            assert np.array_equal(legs, every[young]) and np.array_equal(ages, age[young])
    assert len(track_segments(gens, 0, 0)[0]) == 0


def test_a_mission_without_simulation_has_no_field_colour_bar_or_true_source(logged, tmp_path):
    import dataclasses

    from planner.log.plot import plot_log
    from planner.log.reader import read_log

    log = read_log(logged)
    text = log.mission_text
    assert text is not None and "\n[simulation]" in text
    real = dataclasses.replace(log, mission_text=text[: text.index("\n[simulation]")])  # flown with vehicles
    drawn = plot_log(real, tmp_path / "real.png")
    assert drawn.legend == (
        "track, last 5 generations (older: fainter)",
        "vehicle now",
        "territory",
        "declared source",
    )
    assert "colour bar" not in drawn.boxes and (tmp_path / "real.png").stat().st_size > 20_000


def test_a_path_that_fails_at_the_write_is_one_line_and_exit_2(logged, tmp_path):
    for out, what in (("map.png", "plot"), ("map.gif", "animation")):
        link = tmp_path / out
        link.symlink_to(tmp_path / "gone" / out)  # the directory checks pass, the open fails
        flag = "--plot" if what == "plot" else "--animate"
        run = _planner("replay", str(logged), flag, str(link), "--at", "2")
        assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
        assert run.stderr.strip() == (
            f"planner replay: error: {link}: cannot write the {what} (No such file or directory)"
        )
