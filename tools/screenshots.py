"""``make screenshots``: the pictures of the README and docs/recordings.md (developers, not CI).

1. a small demo in a work directory, from the library: all four methods on scenarios/crh3.toml
   and on crh3_realistic.toml with the bundled tuned gains (their ``run.rrd``), impso-nftsm with
   and without compensation at 64 and 128 ms, a 3-seed sweep of the multi-mode run, a 16 x 12
   IMPSO tune (its ``tune.rrd``) and ``hstrain report`` over them;
2. each recording opened, on the tab a picture shows, in the Rerun web viewer bundled with
   rerun-sdk (``rerun --serve-web``) in Chromium on an Xvfb display, captured from Xvfb's frame
   buffer once the recording shows and the screen stops changing;
3. ``report.html`` captured by headless Chromium, and two report figures fitted to the size;
4. every picture written to docs/images/ at WIDTH x HEIGHT, as a 256-colour PNG, and
   docs/images/SOURCES.json: the hash of every file that draws them (DRAWING_INPUTS) and of
   every picture, which tests/test_screenshots.py compares with the files as they are.

Needs Debian's ``chromium`` and ``xvfb`` (docs/recordings.md); pictures are handled with Pillow,
which matplotlib installs. Run it again when the recordings or the figures change (the test
says so), and look at the pictures before committing.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import functools
import hashlib
import http.server
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"
SOURCES_FILE = IMAGES / "SOURCES.json"
WIDTH, HEIGHT = 1280, 800
CHROMIUM_FLAGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--noerrdialogs",
    "--hide-scrollbars",
    f"--window-size={WIDTH},{HEIGHT}",
)
DEMO_TUNE = {"swarm": 16, "iterations": 12, "duration_s": 60.0}
"""The tune the tune.rrd picture shows: small enough for seconds, large enough to see."""
SWEEP_SEEDS = "1-3"
POLL_S = 1.5
STILL_POLLS = 3
"""Captures of the viewer POLL_S apart that must agree (the viewer loads a recording in bursts)."""
VIEWER_TIMEOUT_S = 120.0
CAPTURE_WORKERS = 2
"""Browsers capturing at once, each on its own Xvfb display."""
VIEWS_TOP_PX, VIEW_TITLE_PX, TIME_PANEL_PX = 64, 28, 30
POINTER_X_PX, POINTER_Y_PX = 1000, 18
"""Where the views start below the viewer's top bar and tabs, a view's title bar, the
collapsed time panel beneath the views; the pointer rests in the empty middle of the top bar."""
COLOURED_SPREAD = 50
"""A pixel is coloured when its channels differ by more than this (grey ones do not)."""
DRAWN_SHARE = 0.0005
"""Share of coloured pixels above which a view shows data (an empty one has none)."""
COLOUR_TOLERANCE, COLOUR_PIXELS = 3, 30
"""A series' colour is in a view when this many pixels are within this of it (0-255): a legend
marker has about 50."""
"""Longest wait for the viewer to load a recording and stop changing."""
DRAWING_INPUTS = (
    "hstrain_cli/output/rerun_log.py",
    "hstrain_cli/output/recording_series.py",
    "hstrain_cli/output/plot_ranges.py",
    "hstrain_cli/output/figures.py",
    "hstrain_cli/output/report.py",
    "hstrain_cli/output/report_document.py",
    "hstrain_cli/output/report_figures.py",
    "hstrain_cli/output/report_tables.py",
    "hstrain_cli/output/runs_io.py",
    "hstrain_cli/output/paper_values.py",
    "scenarios/crh3.toml",
    "scenarios/crh3_realistic.toml",
    "scenarios/crh3_sine.toml",
    "scenarios/crh3.tuned.toml",
    "tools/screenshots.py",
)
"""The files that decide what the pictures show (the simulation's numbers aside)."""
TUNED = "crh3.tuned.toml"


@dataclass(frozen=True)
class Shot:
    """A picture of a recording: which run's recording, on which tab."""

    image: str
    run: str
    tab: str = "Tracking"


SHOTS = (
    Shot("recording-tracking.png", "compare-multimode-tuned"),
    Shot("recording-control.png", "compare-multimode-tuned", "Control"),
    Shot("recording-network.png", "compare-multimode-tuned", "Network"),
    Shot("recording-track.png", "compare-realistic-tuned", "Track"),
    Shot("recording-measurement.png", "compare-realistic-tuned", "Measurement"),
    Shot("recording-tune.png", "tune-impso"),
)
REPORT_FIGURES = {
    "report-figure5-multimode.png": "figure5_multimode_compare-multimode-tuned.png",
    "report-figure3-compensation.png": "figure3_compensation_crh3.tuned.png",
}


def sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def drawing_hashes() -> dict[str, str]:
    """The hash of every file of DRAWING_INPUTS, by path from the repository root."""
    return {name: sha256(ROOT / name) for name in DRAWING_INPUTS}


def free_port() -> int:
    """A TCP port nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_display() -> int:
    """An X display number without a server."""
    return next(n for n in range(90, 200) if not Path(f"/tmp/.X11-unix/X{n}").exists())


def need(*programs: str) -> None:
    """Stop with a one-line hint when a program is missing."""
    missing = [p for p in programs if shutil.which(p) is None]
    if missing:
        sys.exit(
            f"screenshots: missing {', '.join(missing)}; "
            "apt-get install chromium xvfb (docs/recordings.md)"
        )


@contextlib.contextmanager
def running(args: list[str], **kwargs) -> Iterator[subprocess.Popen]:
    """A background process in its own process group, whose members are all ended on exit
    (``rerun`` and ``chromium`` are launchers whose children would outlive them)."""
    process = subprocess.Popen(
        args,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        **kwargs,
    )
    try:
        yield process
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def wait_http(url: str, timeout_s: float = 30.0) -> None:
    """Wait until ``url`` answers."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)


# --- the demo -------------------------------------------------------------------------------------


Colour = tuple[int, int, int]


@dataclass(frozen=True)
class Expected:
    """What a shot shows once loaded: for each view of its grid, in order, the colours that must
    be in it (a legend's markers; none where the legend is hidden or not known)."""

    views: tuple[frozenset[Colour], ...]


def tab_expected(result, scenario, tab: str) -> Expected:
    """The legend colours of each view in one tab of a run's recording."""
    from hstrain_cli.output.plot_ranges import Trace, nominal_plot_px, placement
    from hstrain_cli.output.rerun_log import grid_shape, planned_views

    views = planned_views(result, scenario)[tab]
    plot_px = nominal_plot_px(*grid_shape(len(views)))
    colours = []
    for view in views:
        traces = [Trace(e.t_s, e.values, e.name) for e in view.entities]
        legend = bool(traces) and placement(traces, plot_px).corner is not None
        colours.append(frozenset(e.colour for e in view.entities) if legend else frozenset())
    return Expected(tuple(colours))


def compare_runs(report: Path, recordings: Path) -> dict[str, Expected]:
    """Every method with the tuned gains on the multi-mode and the realistic scenario, and
    a copy of each recording for every shot of another tab; returns what each shot shows."""
    from hstrain_cli.app.reproduce import Steps, run_step
    from hstrain_cli.bundled import bundled_file
    from hstrain_cli.experiment.runs import compare
    from hstrain_cli.output.rerun_log import DEFAULT_TAB, log_run
    from hstrain_cli.scenario import load_scenario

    recordings.mkdir(parents=True, exist_ok=True)
    expected = {}
    for name, scenario_file in (("multimode", "crh3.toml"), ("realistic", "crh3_realistic.toml")):
        scenario = load_scenario(bundled_file(scenario_file), bundled_file(TUNED))
        result = compare(scenario)
        run = f"compare-{name}-tuned"
        run_step(report / run, scenario, "compare", lambda r=result: r, Steps(total=0))
        for shot in SHOTS:
            if shot.run != run:
                continue
            expected[shot.image] = tab_expected(result, scenario, shot.tab)
            if shot.tab != DEFAULT_TAB:
                path = recordings / f"{Path(shot.image).stem}.rrd"
                log_run(result, scenario, path, f"screenshots-{shot.image}", active_tab=shot.tab)
    return expected


def compensation_runs(report: Path) -> None:
    """impso-nftsm with and without compensation on the sine scenario at 64 and 128 ms."""
    from hstrain_cli.app.reproduce import PERIODS_MS, Steps, run_step
    from hstrain_cli.bundled import bundled_file
    from hstrain_cli.experiment.runs import simulate
    from hstrain_cli.scenario import load_scenario

    for period in PERIODS_MS:
        overrides = {"network": {"characteristic_period_ms": period}}
        scenario = load_scenario(bundled_file("crh3_sine.toml"), bundled_file(TUNED), overrides)
        for on in (True, False):
            directory = report / f"compensation-{period}ms-{'on' if on else 'off'}-tuned"
            job = functools.partial(simulate, scenario, compensation=on)
            run_step(directory, scenario, "simulate", job, Steps(total=0))


def sweep_and_tune(report: Path) -> None:
    """A 3-seed sweep of the tuned multi-mode run (Table 4 with intervals) and a small tune."""
    from hstrain_cli.app.sweep import sweep
    from hstrain_cli.app.tune_run import TuneSettings, run_tune
    from hstrain_cli.bundled import bundled_file

    sweep_dir = report / "sweep-multimode-tuned"
    if not (sweep_dir / "summary.csv").exists():
        scenario, params = bundled_file("crh3.toml"), bundled_file(TUNED)
        sweep(sweep_dir, [scenario], params=[params], seeds=SWEEP_SEEDS, workers=1, quiet=True)
    tune_dir = report / "tune-impso"
    if not (tune_dir / "tune.rrd").exists():
        horizon = report.parent / "tune-horizon.toml"
        horizon.write_text(f"[tune]\nduration_s = {DEMO_TUNE['duration_s']}\n")
        settings = TuneSettings(
            scenario_file=str(bundled_file("crh3.toml")),
            params_file=str(horizon),
            optimizer="impso",
            swarm=DEMO_TUNE["swarm"],
            iterations=DEMO_TUNE["iterations"],
            seed=42,
        )
        run_tune(settings, tune_dir, argv=["screenshots"])


def shot_recording(work: Path, shot: Shot) -> Path:
    """The recording a shot opens: the run's own for the first tab, else its copy."""
    if shot.run.startswith("tune"):
        return work / "demo" / shot.run / "tune.rrd"
    if shot.tab == "Tracking":
        return work / "demo" / shot.run / "run.rrd"
    return work / "recordings" / f"{Path(shot.image).stem}.rrd"


@dataclass(frozen=True)
class Demo:
    """What the pictures show: each shot's recording and what it shows loaded, the report page
    and its figures."""

    recordings: dict[str, Path]
    expected: dict[str, Expected]
    report: Path

    @property
    def figures(self) -> Path:
        """The report's figures folder."""
        return self.report.parent / "figures"


def make_demo(work: Path) -> Demo:
    """The runs, the report and the recording of every shot, in ``work``."""
    from hstrain_cli.output.report import write_report
    from hstrain_cli.output.rerun_log import TUNE_VIEWS

    report = work / "demo"
    report.mkdir(parents=True, exist_ok=True)
    expected = compare_runs(report, work / "recordings")
    compensation_runs(report)
    sweep_and_tune(report)
    write_report(report)
    recordings = {shot.image: shot_recording(work, shot) for shot in SHOTS}
    tune = Expected((frozenset(),) * len(TUNE_VIEWS))  # colours unknown here; every view drawn
    expected |= {shot.image: tune for shot in SHOTS if shot.image not in expected}
    return Demo(recordings, expected, report / "report.html")


# --- capturing ------------------------------------------------------------------------------------


def frame_buffer(xwd: Path):
    """The screen of Xvfb's ``-fbdir`` frame buffer (an XWD file, 32 bits per pixel) as an RGB
    Pillow image."""
    from PIL import Image

    data = xwd.read_bytes()
    header = struct.unpack(">25I", data[:100])
    header_size, width, height = header[0], header[4], header[5]
    byte_order, bytes_per_line, colour_entries = header[7], header[12], header[19]
    offset = header_size + 12 * colour_entries
    pixels = np.frombuffer(data, np.uint8, bytes_per_line * height, offset)
    pixels = pixels.reshape(height, bytes_per_line)[:, : 4 * width].reshape(height, width, 4)
    rgb = pixels[:, :, [2, 1, 0]] if byte_order == 0 else pixels[:, :, [1, 2, 3]]
    return Image.fromarray(np.ascontiguousarray(rgb))


def loaded(image) -> bool:
    """Whether the viewer shows a recording's data: its time panel (play buttons, timeline name,
    time bar) fills the bottom strip, which is uniform on the loading, welcome and empty screens
    (grey level standard deviation about 0.03 there, 0.18 or more with a time panel)."""
    strip = np.asarray(image.convert("L"), dtype=float)[HEIGHT - 28 : HEIGHT - 4] / 255.0
    return float(strip.std()) > 0.1


def view_cells(image, count: int) -> list[np.ndarray]:
    """The plot area of each of ``count`` views of the viewer's grid, as RGB arrays."""
    from hstrain_cli.output.rerun_log import grid_shape

    pixels = np.asarray(image.convert("RGB"), dtype=int)[VIEWS_TOP_PX : HEIGHT - TIME_PANEL_PX]
    rows, columns = grid_shape(count)
    height, width = pixels.shape[0] / rows, pixels.shape[1] / columns
    return [
        pixels[round(r * height) + VIEW_TITLE_PX : round((r + 1) * height),
               round(c * width) : round((c + 1) * width)]
        for r in range(rows)
        for c in range(columns)
    ][:count]  # fmt: skip


def view_drawn(cell: np.ndarray, colours: frozenset[Colour]) -> bool:
    """Whether a view shows data (series are drawn in colour, an empty view is grey) and every
    one of ``colours``: while a recording loads, the viewer draws series it has no style for
    yet in colours of its own, and a legend a while after its lines."""
    spread = cell.max(axis=2) - cell.min(axis=2)
    if float((spread > COLOURED_SPREAD).mean()) <= DRAWN_SHARE:
        return False
    return all(
        int((np.abs(cell - np.array(colour)).max(axis=2) <= COLOUR_TOLERANCE).sum())
        >= COLOUR_PIXELS
        for colour in colours
    )


def complete(image, expected: Expected) -> bool:
    """Whether the viewer shows the recording with every view drawn in its series' colours."""
    cells = view_cells(image, len(expected.views))
    return loaded(image) and all(map(view_drawn, cells, expected.views))


def nudge_pointer(display: int) -> None:
    """Move the pointer of ``display`` a few pixels and back to its spot in the top bar: the
    viewer repaints on the motion (an idle viewer draws no next frame, and draws a legend late),
    and no picture shows a pointer or a hover tooltip over the data. Xlib's XWarpPointer,
    through ctypes (libX11 comes with chromium and xvfb)."""
    x11 = ctypes.CDLL("libX11.so.6")
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
    x11.XDefaultRootWindow.restype = ctypes.c_ulong
    x11.XWarpPointer.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_ulong]
    x11.XWarpPointer.argtypes += [ctypes.c_int] * 2 + [ctypes.c_uint] * 2 + [ctypes.c_int] * 2
    x11.XFlush.argtypes = x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    dpy = x11.XOpenDisplay(f":{display}".encode())
    if not dpy:
        return
    root = x11.XDefaultRootWindow(dpy)
    for x in (POINTER_X_PX - 4, POINTER_X_PX):
        x11.XWarpPointer(dpy, 0, root, 0, 0, 0, 0, x, POINTER_Y_PX)
        x11.XFlush(dpy)
        time.sleep(0.05)
    x11.XCloseDisplay(dpy)


def capture_when_still(screen: Screen, out: Path, timeout_s: float, expected: Expected) -> None:
    """Save the screen once the recording shows as ``expected`` and STILL_POLLS captures
    POLL_S apart agree (or at ``timeout_s``, with a warning), nudging the pointer before each."""
    deadline = time.monotonic() + timeout_s
    recent: list[bytes | None] = []
    while True:
        nudge_pointer(screen.display)
        time.sleep(POLL_S)
        image = frame_buffer(screen.buffer)
        recent = [*recent, image.tobytes() if complete(image, expected) else None]
        recent = recent[-STILL_POLLS:]
        still = len(recent) == STILL_POLLS and recent[0] is not None and len(set(recent)) == 1
        if still or time.monotonic() > deadline:
            if not still:
                print(f"screenshots: {out.name} did not settle in {timeout_s:g} s", file=sys.stderr)
            image.save(out)
            return


class FileHandler(http.server.SimpleHTTPRequestHandler):
    """Serves a directory to the web viewer (another port, hence CORS), quietly, and notes
    each path it has sent in full in ``served`` (set by :func:`serving`)."""

    served: dict[str, threading.Event]

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def do_GET(self) -> None:  # noqa: N802 (the base class's name)
        super().do_GET()
        self.served.setdefault(urllib.parse.unquote(self.path), threading.Event()).set()

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (the base class's name)
        pass


@dataclass
class Files:
    """A directory served over HTTP: its port and the paths sent in full."""

    port: int
    served: dict[str, threading.Event]

    def wait_sent(self, path: str, timeout_s: float) -> None:
        """Wait until ``path`` (relative to the directory) has been sent."""
        self.served.setdefault(f"/{path}", threading.Event()).wait(timeout_s)


@contextlib.contextmanager
def serving(directory: Path) -> Iterator[Files]:
    """An HTTP server of ``directory`` on a free port, in a thread."""
    served: dict[str, threading.Event] = {}
    handler_class = type("Handler", (FileHandler,), {"served": served})
    handler = functools.partial(handler_class, directory=str(directory))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield Files(server.server_address[1], served)
    finally:
        server.shutdown()
        server.server_close()


@contextlib.contextmanager
def web_viewer() -> Iterator[int]:
    """``rerun --serve-web``: the web viewer bundled with rerun-sdk, on a free port."""
    web, grpc = free_port(), free_port()
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or "rerun"
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(CI="1", BROWSER="true")  # no analytics files, no browser of rerun's own
    serve = [rerun, "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc)]
    with running(serve, env=env):
        wait_http(f"http://127.0.0.1:{web}")
        yield web


@dataclass(frozen=True)
class Screen:
    """An Xvfb display, the file holding its frame buffer, and the Chromium profile used on
    it (kept from shot to shot, so the browser compiles the viewer's code once)."""

    display: int
    buffer: Path
    profile: Path


def capture_viewer(
    recording: Path, web: int, files: Files, screen: Screen, out: Path, expected: Expected
) -> None:
    """Open ``recording`` (under the directory ``files`` serves) in the web viewer in Chromium
    on ``screen`` and capture it once the file is sent and the screen settles; the viewer
    fetches the .rrd over HTTP in one piece (streaming it through rerun's gRPC proxy sometimes
    left the viewer on its welcome screen)."""
    source = urllib.parse.quote(f"http://127.0.0.1:{files.port}/{recording}", safe="")
    browser = [
        "chromium",
        *CHROMIUM_FLAGS,
        f"--user-data-dir={screen.profile}",
        "--kiosk",
        "--window-position=0,0",
        "--enable-unsafe-swiftshader",
        f"http://127.0.0.1:{web}/?url={source}",
    ]
    env = {**os.environ, "DISPLAY": f":{screen.display}"}
    with running(browser, env=env):
        started = time.monotonic()
        files.wait_sent(str(recording), VIEWER_TIMEOUT_S)
        left_s = VIEWER_TIMEOUT_S - (time.monotonic() - started)
        capture_when_still(screen, out, left_s, expected)


def capture_page(page: Path, out: Path) -> None:
    """A headless Chromium screenshot of the top of ``page``."""
    profile = tempfile.mkdtemp(prefix="hstrain-chromium-")
    try:
        subprocess.run(
            [
                "chromium",
                "--headless",
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile}",
                f"--screenshot={out}",
                page.resolve().as_uri(),
            ],
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=120,
        )
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def fit(source: Path, out: Path) -> None:
    """``source`` fitted into WIDTH x HEIGHT on white (shrunk, never enlarged), as a 256-colour
    PNG without metadata."""
    from PIL import Image

    with Image.open(source) as image:
        picture = image.convert("RGB")
    picture.thumbnail((WIDTH, HEIGHT), Image.Resampling.LANCZOS)
    canvas = Image.new("RGB", (WIDTH, HEIGHT), "white")
    canvas.paste(picture, ((WIDTH - picture.width) // 2, (HEIGHT - picture.height) // 2))
    canvas.quantize(256).save(out, optimize=True)


def write_sources(images: list[str]) -> None:
    """SOURCES.json: what drew the pictures and the pictures themselves, by SHA-256."""
    record = {
        "about": "written by make screenshots (tools/screenshots.py); tests/test_screenshots.py "
        "fails when a file here changed after the pictures were drawn",
        "drawing_inputs": drawing_hashes(),
        "images": {name: sha256(IMAGES / name) for name in sorted(images)},
    }
    SOURCES_FILE.write_text(json.dumps(record, indent=2) + "\n")


@contextlib.contextmanager
def xvfb() -> Iterator[Screen]:
    """An Xvfb display whose frame buffer is a file in a temporary directory, with a fresh
    Chromium profile beside it."""
    display = free_display()
    scratch = Path(tempfile.mkdtemp(prefix="hstrain-xvfb-"))
    args = ["Xvfb", f":{display}", "-screen", "0", f"{WIDTH}x{HEIGHT}x24", "-nolisten", "tcp"]
    try:
        with running([*args, "-fbdir", str(scratch)]):
            time.sleep(1.0)  # its socket exists now: the next free_display skips it
            yield Screen(display, scratch / "Xvfb_screen0", scratch / "chromium-profile")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def capture_shots(work: Path, demo: Demo, raw: Path) -> None:
    """Every shot of SHOTS, CAPTURE_WORKERS at a time (each on its own display)."""
    with contextlib.ExitStack() as stack:
        screens = [stack.enter_context(xvfb()) for _ in range(CAPTURE_WORKERS)]
        web = stack.enter_context(web_viewer())
        files = stack.enter_context(serving(work))

        def capture(k: int) -> None:
            for shot in SHOTS[k::CAPTURE_WORKERS]:
                started = time.monotonic()
                recording = demo.recordings[shot.image].relative_to(work)
                expected = demo.expected[shot.image]
                capture_viewer(recording, web, files, screens[k], raw / shot.image, expected)
                print(f"{shot.image}: {time.monotonic() - started:.0f} s", flush=True)

        with ThreadPoolExecutor(CAPTURE_WORKERS) as pool:
            list(pool.map(capture, range(CAPTURE_WORKERS)))


def main() -> None:
    """Build the demo and write docs/images/*.png and SOURCES.json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--work", type=Path, help="a new directory to build the demo in and keep (default: temp)"
    )
    args = parser.parse_args()
    need("chromium", "Xvfb")
    started = time.monotonic()
    if args.work is not None:
        args.work.mkdir(parents=True)  # a new one: a demo is never mixed with older runs
    work = args.work or Path(tempfile.mkdtemp(prefix="hstrain-screenshots-"))
    try:
        write_pictures(work, started)
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)


def write_pictures(work: Path, started: float) -> None:
    """The demo in ``work``, then every picture and SOURCES.json."""
    demo = make_demo(work)
    print(f"demo: {time.monotonic() - started:.0f} s", flush=True)
    IMAGES.mkdir(parents=True, exist_ok=True)
    raw = work / "raw"
    raw.mkdir(exist_ok=True)
    capture_shots(work, demo, raw)
    capture_page(demo.report, raw / "report.png")
    names = [shot.image for shot in SHOTS] + ["report.png"]
    for name in names:
        fit(raw / name, IMAGES / name)
    for name, figure in REPORT_FIGURES.items():
        fit(demo.figures / figure, IMAGES / name)
    write_sources([*names, *REPORT_FIGURES])
    for path in sorted(IMAGES.glob("*.png")):
        print(f"{path.relative_to(ROOT)}: {path.stat().st_size // 1024} KiB")
    print(f"make screenshots: {time.monotonic() - started:.0f} s")


if __name__ == "__main__":
    main()
