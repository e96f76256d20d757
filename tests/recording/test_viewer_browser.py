"""A replay opened in the real viewer (Lichtblick's web build) in headless Chromium, with the
shipped layout: what a person sees, asserted on the viewer's own text and on pixels.

``../shared/viewer/check.mjs`` serves the app and the file, opens the recording, imports
recording/layouts/formations-layout.json, seeks to the middle, screenshots every panel, then plays the
run from the start (the Log lists what is played past). The screenshots and summary.json stay
in test-artifacts/viewer-replay/ (or $FORMATIONS_ARTIFACTS/viewer-replay/) for a person to
look at. Skips, saying why, where the viewer, node, Chromium or playwright-core is absent
(.ci/run installs the last two).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest
from matplotlib.colors import rgb_to_hsv
from numpy.typing import NDArray
from scipy import ndimage

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from recording.reader import RecordedMessage, RecordingError, iter_messages, read_recording
from recording.scene import PALETTE

REPO = Path(__file__).resolve().parents[2]
SCENARIO = Path(__file__).parent / "cases" / "viewer-check.toml"
LAYOUT = REPO / "recording" / "layouts" / "formations-layout.json"
NODE_MODULES = Path(os.environ.get("FORMATIONS_NODE_MODULES", REPO / ".ci" / "node" / "node_modules"))
CHROMIUM = os.environ.get("FORMATIONS_CHROMIUM", shutil.which("chromium") or "/usr/bin/chromium")
ARTIFACTS = Path(os.environ.get("FORMATIONS_ARTIFACTS", REPO / "test-artifacts"))

pytestmark = pytest.mark.multiprocess


def _driver_dir(viewer_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with the browser drivers and playwright-core beside them (skips if absent)."""
    if shutil.which("node") is None:
        pytest.skip("node is not installed: the browser driver cannot run")
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium, as .ci/run does)")
    if not (NODE_MODULES / "playwright-core").is_dir():
        pytest.skip(f"no playwright-core in {NODE_MODULES} (.ci/run installs it from npm)")
    work = tmp_path_factory.mktemp("viewer")
    shutil.copy(viewer_dir / "check.mjs", work / "check.mjs")
    shutil.copy(Path(__file__).parent / "live_check.mjs", work / "live_check.mjs")
    (work / "node_modules").symlink_to(NODE_MODULES)
    return work


@pytest.fixture(scope="module")
def replay(viewer_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The viewer's summary of the replay, plus the recording's topics and the output folder."""
    work = _driver_dir(viewer_dir, tmp_path_factory)
    scenario = load_scenario(SCENARIO)
    mcap = work / "viewer-check.mcap"
    run_scenario(scenario, scenario_params(scenario), out=mcap, mode="inprocess")
    out = ARTIFACTS / "viewer-replay"
    shutil.rmtree(out, ignore_errors=True)
    started = time.monotonic()
    done = subprocess.run(
        [
            "node",
            str(work / "check.mjs"),
            "--app",
            str(viewer_dir / "lichtblick-web"),
            "--mcap",
            str(mcap),
            "--layout",
            str(LAYOUT),
            "--out",
            str(out),
            "--seek",
            "0.5",
            "--raw-topic",
            "",
            "--follow",
            "team_leader",
            "--play-speed",
            "3",
            "--chromium",
            CHROMIUM,
            "--timeout",
            "420",
        ],
        capture_output=True,
        text=True,
        timeout=480,
        check=False,
    )
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    summary["_exit"], summary["_log"] = done.returncode, done.stdout[-3000:] + done.stderr[-3000:]
    summary["_seconds"] = time.monotonic() - started
    summary["_out"] = out
    summary["_topics"] = sorted({m.topic for m in iter_messages(mcap) if isinstance(m, RecordedMessage)})
    summary["_circles"] = len(scenario.world.circles)
    summary["_robots"] = [r.id for r in scenario.robots]
    print(f"the browser check took {summary['_seconds']:.0f} s; screenshots in {out}")
    return summary


def _image(replay: dict[str, Any], name: str) -> NDArray[np.int_]:
    path = replay["_out"] / f"{name}.png"
    assert path.is_file(), f"no screenshot {path}: {replay.get('problemsFound', replay.get('fatal'))}"
    return np.rint(matplotlib.image.imread(path)[..., :3] * 255).astype(int)


def _robot_rgb(robot: int) -> NDArray[np.int_]:
    return np.rint(np.array(PALETTE[robot % len(PALETTE)]) * 255).astype(int)


def _near(image: NDArray[np.int_], rgb: NDArray[np.int_], tolerance: float) -> NDArray[np.bool_]:
    return np.asarray(np.linalg.norm(image - rgb, axis=-1) < tolerance)


def _of_hue(image: NDArray[np.int_], robot: int) -> NDArray[np.bool_]:
    """Pixels of the robot's hue, light or dark (plots draw antialiased lines and dark points)."""
    hsv = rgb_to_hsv(image / 255.0)
    hue = rgb_to_hsv(np.array(PALETTE[robot % len(PALETTE)]))[0]
    off = np.abs((hsv[..., 0] - hue + 0.5) % 1.0 - 0.5)
    return np.asarray((hsv[..., 1] > 0.4) & (hsv[..., 2] > 0.15) & (off < 0.04))


def _blobs(mask: NDArray[np.bool_], min_px: int) -> list[int]:
    """The sizes of the connected regions of ``mask`` of at least ``min_px`` pixels."""
    labels, count = ndimage.label(mask)
    sizes = np.bincount(labels.ravel())[1:]
    return [int(s) for s in sizes if s >= min_px]


def test_the_recording_and_layout_open_with_no_problems(replay: dict[str, Any]) -> None:
    assert replay["_exit"] == 0 and replay["ok"], replay.get("fatal") or replay["_log"]
    assert replay["pageErrors"] == [], replay["pageErrors"]
    assert replay["problemsTab"] == [], replay["problemsTab"]
    # the one screenshot taken while the app is busy playing may time out on a loaded machine
    problems = [p for p in replay["problemsFound"] if "C-3D-midplay" not in p]
    assert problems == [], problems


def test_the_topics_tab_lists_every_channel(replay: dict[str, Any]) -> None:
    assert sorted(set(replay["topicsTab"])) == replay["_topics"]
    assert {"/world/truth", "/scene", "/scene/arena", "/tf", "/events", "/robot/3/diag"} <= set(replay["_topics"])


@pytest.mark.parametrize("plot", ["heading", "speed", "desired"])
def test_each_plot_draws_every_robots_line(replay: dict[str, Any], plot: str) -> None:
    image = _image(replay, f"A-Plot_{plot}")
    config = json.loads(LAYOUT.read_text())["configById"][f"Plot!{plot}"]
    legend = config["sidebarDimension"] + 20  # the legend on the left: a swatch per robot
    for robot in replay["_robots"]:
        drawn = int(_of_hue(image[:, legend:], robot).sum())
        assert drawn > 150, f"plot {plot}: {drawn} px of robot {robot}'s colour"
    for robot in replay["_robots"]:  # the legend names every robot, readable
        assert f"robot {robot}" in replay["panels"][f"A:Plot!{plot}"]


def test_after_a_seek_the_3d_panel_shows_one_disc_per_robot_in_its_colour(replay: dict[str, Any]) -> None:
    image = _image(replay, "A-3D_leader")
    for robot in replay["_robots"]:
        discs = _blobs(_near(image, _robot_rgb(robot), 60), 150)
        assert len(discs) == 1, f"robot {robot}: regions of its colour {discs} (one disc expected)"


def test_after_a_seek_the_arena_shows_the_walls_and_every_obstacle(replay: dict[str, Any]) -> None:
    _assert_walls_and_obstacles(_image(replay, "A-3D_arena"), replay["_circles"])


def _assert_walls_and_obstacles(image: NDArray[np.int_], circles: int) -> None:
    grey = (np.ptp(image, axis=-1) <= 6) & (image[..., 0] >= 50) & (image[..., 0] <= 85)
    labels, count = ndimage.label(grey)
    sizes = np.bincount(labels.ravel())[1:]
    walls = int(np.argmax(sizes)) + 1
    rows, cols = np.nonzero(labels == walls)
    # the walls: one closed outline, wider than high as the arena (15 m x 8 m), hollow
    width, height = cols.max() - cols.min(), rows.max() - rows.min()
    assert width > 60 and 1.4 < width / height < 2.4, (width, height)
    assert sizes[walls - 1] < 0.2 * width * height
    inside = [s for k, s in enumerate(sizes, 1) if k != walls and s >= 8]
    assert len(inside) == circles, f"obstacle regions {inside}"


def test_the_log_shows_the_formation_switches(replay: dict[str, Any]) -> None:
    text = replay["panels"]["C:RosOut!events"]
    assert "formation switch to diamond" in text and "formation switch to column" in text, text
    played = " ".join(replay.get("logLinesSeenWhilePlaying", []))
    assert "formation switch to diamond" in played


# --- the live view, during a realtime run ----------------------------------------------


def _two_free_ports() -> int:
    """A port P with P and P + 1 free on 127.0.0.1 (the live view's two endpoints)."""
    for _ in range(50):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = int(probe.getsockname()[1])
        try:
            for candidate in (port, port + 1):
                with socket.socket() as s:
                    s.bind(("127.0.0.1", candidate))
        except OSError:
            continue
        return port
    raise OSError("no two adjacent free ports on 127.0.0.1")


@pytest.fixture(scope="module")
def live(viewer_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Lichtblick connected to ``--live``'s foxglove.websocket.v1 endpoint during a realtime run.

    A run that records no tick at all (it never started, so the viewer never connects) is
    tried once more, with the first run's stderr printed; every check stays as it is.
    """
    try:
        return _live_check(viewer_dir, tmp_path_factory)
    except RecordingError as error:
        print(f"the live run recorded no tick ({error}); trying once more")
        return _live_check(viewer_dir, tmp_path_factory)


def _live_check(viewer_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    work = _driver_dir(viewer_dir, tmp_path_factory)
    port = _two_free_ports()
    out = ARTIFACTS / "viewer-live"
    shutil.rmtree(out, ignore_errors=True)
    started = time.monotonic()
    # the viewer first: it retries the connection until the run's recorder serves it,
    # so it is subscribed before the run's first tick, whatever the machine's load
    viewer = subprocess.Popen(
        [
            "node",
            str(work / "live_check.mjs"),
            "--app",
            str(viewer_dir / "lichtblick-web"),
            "--ws",
            f"ws://127.0.0.1:{port + 1}",
            "--layout",
            str(LAYOUT),
            "--out",
            str(out),
            "--until",
            "formation switch to column",
            "--timeout",
            "150",
            "--chromium",
            CHROMIUM,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    run: subprocess.Popen[str] | None = None
    lines: list[str] = []
    try:
        assert viewer.stdout is not None
        for line in viewer.stdout:  # bounded by the driver's own watchdog
            lines.append(line)
            if "layout imported" in line:
                break
        assert "layout imported" in "".join(lines), f"the viewer did not start: {''.join(lines)[-3000:]}"
        run = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "deploy.cli",
                "run",
                str(SCENARIO),
                "--mode",
                "realtime",
                "--duration",
                "120",
                "--live",
                str(port),
                "--out",
                str(work / "live.mcap"),
                "--quiet",
            ],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        lines += viewer.stdout.readlines()
        viewer_code = viewer.wait(timeout=400)
        # the viewer has seen what it needs; the run (120 s, so it outlasts a slow browser)
        # is stopped the way a user stops it: SIGTERM finishes the recording
        if run.poll() is None:
            run.terminate()
        code = run.wait(timeout=60)
    finally:
        for process in (viewer, run):
            if process is not None and process.poll() is None:
                process.terminate()
                process.wait(timeout=30)
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    summary["_exit"], summary["_log"] = viewer_code, "".join(lines)[-3000:]
    print(f"the live check took {time.monotonic() - started:.0f} s; screenshots in {out}")
    summary["_run_exit"] = code
    if run is not None and run.stderr is not None:
        print("the run's stderr:", run.stderr.read()[-3000:])
    summary["_recorded"] = read_recording(work / "live.mcap")
    summary["_out"] = out
    summary["_robots"] = [r.id for r in load_scenario(SCENARIO).robots]
    summary["_circles"] = len(load_scenario(SCENARIO).world.circles)
    return summary


def test_live_the_viewer_connects_with_no_problems_and_lists_the_live_channels(live: dict[str, Any]) -> None:
    assert live["_exit"] == 0 and live["ok"], live.get("fatal") or live["_log"]
    # stopped by SIGTERM once the viewer was done (143), or ended on its own first (0) when
    # the browser was slower than the run; either way the recording is finished
    assert live["_run_exit"] in (0, 143), live["_run_exit"]
    assert live["_recorded"].complete and len(live["_recorded"].truths) > 0
    assert live["pageErrors"] == [], live["pageErrors"]
    assert live["problemsTab"] == [], live["problemsTab"]
    assert sorted(set(live["topicsTab"])) == ["/events", "/scene", "/scene/arena", "/tf"]


def test_live_the_3d_panels_show_every_robot_the_walls_and_obstacles(live: dict[str, Any]) -> None:
    image = _image(live, "live-3D_leader")
    for robot in live["_robots"]:
        discs = _blobs(_near(image, _robot_rgb(robot), 60), 150)
        assert len(discs) == 1, f"robot {robot}: regions of its colour {discs} (one disc expected)"
    _assert_walls_and_obstacles(_image(live, "live-3D_arena"), live["_circles"])


def test_live_the_log_shows_the_formation_switch(live: dict[str, Any]) -> None:
    # the switch at 18 s; the one at 8 s may come before the viewer's retry reaches the
    # server (a live server sends only what happens after a client subscribes)
    assert live["logSeenUntil"], live["panels"].get("RosOut!events")
    assert "formation switch to column" in live["panels"]["RosOut!events"]
