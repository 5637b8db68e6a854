"""What a user does with a pipeline run: open its report in a browser, flash and play its table.

Both tests use one tiny pipeline run (``tiny_pipeline_run`` in conftest.py, shared with
tests/test_pipeline.py):

* **The report in a real browser.** ``report.html`` is served over HTTP beside a small page that
  loads it in a 1280 x 900 frame; headless Chromium (the Debian package ``chromium-headless-shell``,
  installed by ``.ci/run`` as root) renders it, and a script reads the laid-out page: the verdict's
  heading and its summary line lie inside the first screen, are displayed and not hidden, and every
  figure has loaded (``complete`` and a non-zero ``naturalWidth``). ``--dump-dom`` returns the
  page after the load event, which waits for the frame and its images.
* **The table on the simulated board.** The firmware the pipeline built (``RUN/firmware``) runs in
  simavr with its UART on a pseudo-terminal (``make -C RUN/firmware/firmware pty``), and
  ``learned.play --table RUN/export`` checks that the board holds that table and plays a profile; every
  duty the board then drives equals the host model of the table's profile.

Without Chromium or the AVR toolchain a test is skipped with the install command, except under
``CI=true``, where it fails.
"""

from __future__ import annotations

import functools
import http.server
import json
import os
import shutil
import subprocess
import threading

import numpy as np
import pytest

from learned.deploy import board as bd
from learned.deploy.firmware_model import play

from test_firmware import PACKAGES, _toolchain_missing
from test_play import Sim, _cli, _played

CHROMIUM = ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")
PROBE = """<!doctype html><html><body style="margin:0">
<iframe id="f" src="report.html" style="width:1280px;height:900px;border:0"></iframe>
<pre id="out">not run</pre>
<script>
document.getElementById("f").addEventListener("load", function () {
  var d = this.contentDocument, w = this.contentWindow, res = {};
  function seen(el) {
    if (!el) return null;
    var r = el.getBoundingClientRect(), s = w.getComputedStyle(el);
    return {top: r.top, bottom: r.bottom, height: r.height, width: r.width, display: s.display,
            visibility: s.visibility, opacity: s.opacity, text: el.textContent.trim().slice(0, 200)};
  }
  var h = Array.prototype.filter.call(d.querySelectorAll("h2"), function (e) {
    return e.textContent.trim() === "Verdict"; })[0] || null;
  res.heading = seen(h);
  res.summary = seen(h ? h.nextElementSibling : null);
  res.images = Array.prototype.map.call(d.images, function (im) {
    return {alt: im.alt, complete: im.complete, width: im.naturalWidth, height: im.naturalHeight}; });
  document.getElementById("out").textContent = JSON.stringify(res);
});
</script></body></html>
"""


def _browser() -> str | None:
    for name in CHROMIUM:
        path = shutil.which(name)
        if path:
            return path
    return None


def _require(missing: str | None, install: str):
    if missing and os.environ.get("CI") == "true":
        pytest.fail(f"CI=true but {missing} is missing; .ci/run must install {install}")
    if missing:
        pytest.skip(f"{missing} not found; install it with: apt-get install {install}")


@pytest.fixture(scope="module")
def run(tiny_pipeline_run):
    run, _, _, proc = tiny_pipeline_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run


@pytest.mark.slow
def test_report_shows_its_verdict_on_the_first_screen_and_loads_its_figures(run, tmp_path):
    browser = _browser()
    _require(None if browser else "a headless Chromium", "chromium-headless-shell")
    site = tmp_path / "site"
    site.mkdir()
    (site / "report.html").write_bytes((run / "report.html").read_bytes())
    (site / "probe.html").write_text(PROBE)
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(site))
    handler.log_message = lambda *a, **k: None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/probe.html"
        proc = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1400,1000",
                               "--virtual-time-budget=20000", f"--user-data-dir={tmp_path / 'profile'}",
                               "--dump-dom", url], capture_output=True, text=True, timeout=120)
    finally:
        server.shutdown()
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = proc.stdout
    start, end = dom.index('<pre id="out">') + len('<pre id="out">'), dom.index("</pre>")
    res = json.loads(dom[start:end].replace("&quot;", '"').replace("&amp;", "&").replace("&lt;", "<")
                     .replace("&gt;", ">"))

    verdict = json.loads((run / "report.json").read_text())["verdict"]
    for part in ("heading", "summary"):
        el = res[part]
        assert el is not None, f"no verdict {part} on the page"
        assert el["display"] != "none" and el["visibility"] == "visible" and float(el["opacity"]) > 0.5
        assert el["height"] > 5 and el["width"] > 50
        assert 0 <= el["top"] and el["bottom"] <= 900, f"verdict {part} below the first screen: {el}"
    assert res["summary"]["text"] == verdict["summary"]
    assert len(res["images"]) >= 3, res["images"]
    broken = [im["alt"] for im in res["images"] if not (im["complete"] and im["width"] > 100 and im["height"] > 50)]
    assert not broken, f"figures that did not load: {broken}"


@pytest.fixture(scope="module")
def board_of_run(run):
    missing = _toolchain_missing()
    _require(missing and f"the AVR toolchain ({missing})", PACKAGES)
    fw = run / "firmware" / "firmware"
    elf = fw / "build" / "catapult_player.elf"
    assert elf.is_file() and (fw / "build" / "catapult_player.hex").is_file(), "the pipeline built no .elf/.hex"
    res = subprocess.run(["make", "-s", "-C", str(fw), "pty"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return elf, fw / "build" / "uart_pty"


@pytest.mark.slow
def test_the_pipelines_table_plays_on_the_board_it_built(run, board_of_run, tmp_path, capsys):
    ex = bd.ExportedTable.load(run / "export")
    i = ex.table.n_profiles - 1
    sim = Sim(*board_of_run, tmp_path / "trace.csv")
    try:
        code, out, err = _cli(["--port", sim.port, "--table", str(run / "export"), "--profile", str(i),
                               "--boot-wait", "0"], capsys)
        assert code == 0, err
        assert f"table crc {ex.crc16:04x} (matches" in out
        assert f"board: play {i}" in out and f"board: done {i}" in out
        want = play(ex.table.counts[i], ex.table.ticks_per_knot, ex.table.count_max)
        np.testing.assert_array_equal(_played(sim.writes(), want.size), want)
        assert np.max(np.abs(want)) <= ex.table.count_max
    finally:
        sim.close()
