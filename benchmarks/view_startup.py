"""How fast ``qdtraj view`` is up, and the rate its playback reaches (printed, never asserted).

    python benchmarks/view_startup.py RUN_DIR [--port PORT]

1. ``qdtraj view RUN_DIR`` in a new process, a headless Chromium already open (as a user's
   browser is): the seconds until the command prints its URL, and until the page is interactive
   (its panel drawn, the scene received).
2. The same page served from this process: an elite plays for a few seconds while the browser
   watches; the steps per second the server showed and the browser displayed.

Chromium is Debian's (``apt-get install chromium``), driven by playwright; on a machine without a
GPU it renders in software (SwiftShader), slower than a user's browser.
"""

from __future__ import annotations

import argparse
import re
import shutil
import socket
import subprocess
import sys
import time

PLAY_SECONDS = 3.0
SAMPLE_SECONDS = 0.25
BROWSER_ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
STEP_TEXT = re.compile(r"step (\d+) \(")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def displayed_step(page) -> int:
    text = page.get_by_text(STEP_TEXT).first.inner_text()
    return int(STEP_TEXT.search(text).group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=shutil.which("chromium"), args=BROWSER_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 800})

        port = free_port()
        command = [
            sys.executable,
            "-c",
            "import sys; from qdtraj_maniskill.cli import main; sys.exit(main())",
            "view",
            args.run_dir,
            "--port",
            str(port),
        ]
        started = time.perf_counter()
        server = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
        try:
            line = server.stdout.readline()
            printed = time.perf_counter() - started
            page.goto(f"http://127.0.0.1:{port}/")
            page.get_by_label("play").wait_for(timeout=60_000)
            page.get_by_text(STEP_TEXT).first.wait_for(timeout=60_000)
            interactive = time.perf_counter() - started
        finally:
            server.terminate()
            server.wait(timeout=15)
        print(line.strip())
        print(
            f"URL printed {printed:.2f} s after the command; "
            f"page interactive (panel and scene) {interactive:.2f} s after it"
        )

        from qdtraj_maniskill.uses.view.app import ViewApp
        from qdtraj_maniskill.uses.view.server import CONTROL_RATE_HZ

        app = ViewApp(args.run_dir, port=free_port())
        try:
            page.goto(app.url)
            page.get_by_text(STEP_TEXT).first.wait_for(timeout=60_000)
            app.page.frame_times.clear()
            app.page.play.value = True
            length = len(app.page._frames)
            first_time, step = time.perf_counter(), displayed_step(page)
            shown = 0
            while time.perf_counter() - first_time < PLAY_SECONDS:
                time.sleep(SAMPLE_SECONDS)
                now = displayed_step(page)
                shown += (now - step) % length  # samples closer than one loop: the difference is unambiguous
                step = now
            last_time = time.perf_counter()
            app.page.play.value = False
            print(
                f"playback at speed 1x: the server showed {app.page.playback_rate():.1f} steps/s, "
                f"the browser displayed {shown / (last_time - first_time):.1f} steps/s "
                f"(control rate {CONTROL_RATE_HZ} Hz, {length} frames)"
            )
        finally:
            app.stop()
            browser.close()


if __name__ == "__main__":
    main()
