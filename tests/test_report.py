"""The HTML report over an output folder, checked as a file and in a real browser (Chromium)."""

from __future__ import annotations

import base64
import csv
import dataclasses
import io
import os
import re
import shutil
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

from twip_fmu.report import page as report
from twip_fmu.report.animate import animate
from twip_fmu.simulate.closed_loop import CLOSED_LOOP_DIR, load_closed_loop, run_closed_loop
from twip_fmu.simulate.scenario import SCENARIO_DIR, load_scenario, run_scenario

pytestmark = pytest.mark.slow

#: Debian's browser; another Chromium build may be named by this variable.
CHROMIUM = os.environ.get("TWIP_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"


@dataclasses.dataclass(frozen=True)
class Run:
    folder: Path
    tilt: Any  # the scenario's ScenarioResult
    push: Any  # the closed loop's ClosedLoopResult
    sweep_fallen: tuple[int, int]  # (fallen runs, runs with a value)


@pytest.fixture(scope="module")
def run(fmu_path: Path, controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Run:
    """A folder laid out as `make run` writes it: a scenario with its animation, a closed loop
    (the push, shortened to 2 s) and a sweep table."""
    out = tmp_path_factory.mktemp("out")
    tilt = run_scenario(load_scenario(SCENARIO_DIR / "positive_tilt.toml"), fmu=fmu_path,
                        out_dir=out)  # fmt: skip
    animate(out / "positive_tilt.csv", out / "positive_tilt.gif", speed=4.0)
    push = dataclasses.replace(load_closed_loop(CLOSED_LOOP_DIR / "push_disturbance.toml"),
                               stop_time=2.0)  # fmt: skip
    loop = run_closed_loop(push, plant=fmu_path, controller=controller_fmu,
                           out_dir=out / "closed_loop")  # fmt: skip
    # A sweep's table as twip_fmu.sweep.core.write_csv lays it out; one run failed (empty cells).
    rows = [
        (0, 5.0, 2.1, 1.0, "ok", ""),
        (1, 10.0, "", 0.0, "ok", ""),
        (2, 15.0, 2.0, 1.0, "ok", ""),
        (3, 20.0, "", "", "error", "doStep refused"),
    ]
    sweeps = out / "sweeps"
    sweeps.mkdir()
    with (sweeps / "grid.csv").open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["run", "m_B", "fall_time", "fallen", "status", "error"])
        writer.writerows(rows)
    fallen = [float(r[3]) for r in rows if r[3] != ""]
    return Run(out, tilt, loop, (round(sum(fallen)), len(fallen)))


@pytest.fixture(scope="module")
def page(run: Run) -> Path:
    return report.build_report(run.folder).path


def _section(html: str, anchor: str) -> str:
    match = re.search(rf'<section id="{anchor}".*?</section>', html, re.S)
    assert match is not None, f"no section {anchor}"
    return match.group(0)


def test_page_is_self_contained_and_summarises_each_result(run: Run, page: Path) -> None:
    html = page.read_text(encoding="utf-8")
    # Nothing to fetch: every src is inline; only the file links point beside the page.
    assert not re.search(r'src="(?!data:)', html)
    assert "http://" not in html.replace("http://www.w3.org/2000/svg", "")
    assert "https://" not in html
    tilt = _section(html, "scenario-positive_tilt")
    first = int(next(i for i, f in enumerate(run.tilt.result["fallen"]) if f))
    assert f"at t = {run.tilt.result['time'][first]:.4g} s" in tilt
    check = run.tilt.paper[0]
    verdict = "agrees" if check.fall_time_agrees else "differs"
    assert re.search(rf"fall time \(Kane.*?<td>{verdict}</td>", tilt, re.S)
    # The animation is the GIF beside the CSV, with all its frames.
    gif = re.search(r'class="animation"><img [^>]*src="data:image/gif;base64,([^"]+)"', tilt)
    assert gif is not None
    with Image.open(io.BytesIO(base64.b64decode(gif.group(1)))) as image:
        assert image.n_frames > 1
    assert 'href="positive_tilt.csv"' in tilt
    push = _section(html, "closed_loop-push_disturbance")
    settled = run.push.settling_time()
    assert settled is not None
    # The report's settling instant, found from the CSV, is the one cosim computes.
    found = re.search(r"from t = ([0-9.]+) s \(([0-9.]+) s after t = 1 s\)", push)
    assert found is not None, push[:2000]
    assert float(found.group(2)) == pytest.approx(settled, abs=2e-3)
    assert 'class="animation still"' in push  # no GIF: a still of the last row
    assert 'href="closed_loop/push_disturbance.csv"' in push
    sweep = _section(html, "sweep-grid")
    yes, of = run.sweep_fallen
    assert f"{yes}/{of} fallen" in sweep and "4: 3 ran, 1 failed" in sweep


def test_bad_folder_is_a_user_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert report.main([str(tmp_path / "none")]) == 2
    assert "no such folder" in capsys.readouterr().err
    (tmp_path / "notes.csv").write_text("a,b\n1,2\n")
    assert report.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no result CSV" in err and "Traceback" not in err
    assert report.main([str(tmp_path), "--scenarios", str(tmp_path / "x")]) == 2
    assert "no such folder of scenario files" in capsys.readouterr().err


def test_report_in_chromium(run: Run, page: Path, tmp_path: Path) -> None:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the browser test needs Playwright's Python package: pip install playwright")
    if not Path(CHROMIUM).is_file():
        pytest.fail(f"no Chromium at {CHROMIUM}: apt-get install -y chromium (or set "
                    "TWIP_CHROMIUM to a Chromium executable)")  # fmt: skip
    screenshot = tmp_path / "report.png"
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"],
                                     timeout=30_000)  # fmt: skip
        try:
            tab = browser.new_page(viewport={"width": 1300, "height": 900})
            tab.set_default_timeout(20_000)
            tab.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            tab.on("pageerror", lambda e: errors.append(str(e)))
            # Offline: the page must not need the network for anything.
            tab.route("http*://**", lambda route: route.abort())
            tab.goto(page.as_uri())
            tab.wait_for_selector("body[data-ready='1']")
            images = tab.evaluate(
                "Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth])"
            )
            assert len(images) == 4  # per time series: its animation (or still) and figure
            assert all(done and width > 0 for _, done, width in images), images
            charts = tab.evaluate(
                "Array.from(document.querySelectorAll('.chart svg')).map(s => "
                "Array.from(s.querySelectorAll('polyline')).map("
                "p => p.getAttribute('points').split(' ').length))"
            )
            assert charts and all(c and min(c) >= 2 for c in charts), charts
            first = tab.locator("#scenario-positive_tilt .chart svg").first
            first.hover(position={"x": 300, "y": 100})
            readout = tab.locator("#scenario-positive_tilt .readout").first.text_content()
            assert readout is not None and readout.startswith("t = ") and "phi = " in readout
            ticks = "el => Array.from(el.querySelectorAll('text')).map(t => t.textContent)"
            before = first.evaluate(ticks)
            tab.locator("#scenario-positive_tilt button.fall").click()
            after = first.evaluate(ticks)
            assert after != before  # zoomed: other time ticks
            tab.evaluate("window.scrollTo(0, 0)")
            tab.screenshot(path=str(screenshot))
            assert tab.evaluate("document.body.dataset.errors || ''") == ""
        finally:
            browser.close()
    assert errors == []
    with Image.open(screenshot) as shot:
        assert shot.size == (1300, 900)
        # Not a blank page: the header's dark blue and the text make many distinct colours.
        assert len(shot.convert("RGB").getcolors(maxcolors=1 << 20) or []) > 50
    kept = os.environ.get("TWIP_REPORT_SCREENSHOT")
    if kept:
        shutil.copyfile(screenshot, kept)
