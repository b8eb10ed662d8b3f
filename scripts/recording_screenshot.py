"""A screenshot of the rerun web viewer on a recording, as a user opening it sees it.

    python scripts/recording_screenshot.py                      # docs/recording.png of a fresh
                                                                # default run (citlalli run)
    python scripts/recording_screenshot.py --rrd run.rrd --out shot.png

Runs ``citlalli run`` (the default scenario) into a temporary folder unless ``--rrd`` is given,
serves the recording with ``rerun --serve-web`` bound to 127.0.0.1 on two free ports, opens the
viewer in headless Chromium (Debian's ``chromium`` package) with software rendering and
``&renderer=webgl`` (rerun 0.41's WebGPU path fails on a software rasterizer), waits
``--wait-s`` and then until the page stops changing (the viewer has loaded the recording:
minutes on two busy cores with software rendering; at most ``--max-wait-s``), and writes
the PNG (Chrome's DevTools protocol over a pipe: no extra package). Needs no network beyond
the loopback; stops the server and the browser it started.
"""

from __future__ import annotations

import argparse
import base64
import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise RuntimeError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")


def find_exe(names: list[str]) -> str:
    for n in names:
        p = shutil.which(n) or (Path(sys.executable).parent / n)
        if p and Path(p).exists():
            return str(p)
    raise SystemExit(f"none of {names} found (apt-get install chromium; pip install rerun-sdk)")


class DevTools:
    """Chrome's DevTools protocol over ``--remote-debugging-pipe`` (fd 3: commands in, fd 4:
    replies and events out, each message JSON ended by a NUL byte)."""

    def __init__(self, cmd: list[str]):
        self._to_r, self._to_w = os.pipe()
        self._from_r, self._from_w = os.pipe()
        # The child reads fd 3 and writes fd 4.
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, pass_fds=(3, 4),
            preexec_fn=self._fds, start_new_session=True,
        )  # fmt: skip
        os.close(self._to_r)
        os.close(self._from_w)
        self._buf = b""
        self._id = 0

    def _fds(self) -> None:  # in the child, before exec: out of the way of 3 and 4 first
        a = fcntl.fcntl(self._to_r, fcntl.F_DUPFD, 10)
        b = fcntl.fcntl(self._from_w, fcntl.F_DUPFD, 10)
        os.dup2(a, 3)
        os.dup2(b, 4)

    def call(self, method: str, session: str | None = None, **params) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._to_w, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                chunk = os.read(self._from_r, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the pipe during {method}")
                self._buf += chunk
            line, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(line)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def close(self) -> None:
        try:
            self.call("Browser.close")
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        os.close(self._to_w)
        os.close(self._from_r)


def capture(cmd: list[str], wait_s: float, size: tuple[int, int], max_wait_s: float) -> bytes:
    """Open the page, wait ``wait_s`` (real time: the viewer compiles its WebAssembly and
    loads the recording) and until the page stops changing, and return a PNG of the window."""
    dt = DevTools(cmd)
    try:
        deadline = time.monotonic() + 30
        page = None
        while page is None and time.monotonic() < deadline:
            targets = dt.call("Target.getTargets")["targetInfos"]
            page = next((x for x in targets if x["type"] == "page"), None)
            time.sleep(0.2)
        if page is None:
            raise RuntimeError("chromium opened no page")
        session = dt.call("Target.attachToTarget", targetId=page["targetId"], flatten=True)[
            "sessionId"
        ]
        w, h = size
        dt.call(
            "Emulation.setDeviceMetricsOverride", session=session, width=w, height=h,
            deviceScaleFactor=1, mobile=False,
        )  # fmt: skip
        time.sleep(wait_s)
        shot = dt.call("Page.captureScreenshot", session=session, format="png")["data"]
        # Then until two shots 20 s apart are the same (the viewer has taken in the whole
        # recording and stopped redrawing), or max_wait_s.
        waited = wait_s
        while waited < max_wait_s:
            time.sleep(20.0)
            waited += 20.0
            again = dt.call("Page.captureScreenshot", session=session, format="png")["data"]
            if again == shot:
                break
            shot = again
        print(f"captured after {waited:.0f} s", file=sys.stderr)
        return base64.b64decode(shot)
    finally:
        dt.close()


def screenshot(
    rrd: Path, out: Path, wait_s: float, size: str, theme: str | None, max_wait_s: float = 600
) -> None:
    rerun = find_exe(["rerun"])
    chromium = find_exe(["chromium", "chromium-browser", "google-chrome"])
    web, grpc = free_port(), free_port()
    server = subprocess.Popen(
        [rerun, "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web),
         "--port", str(grpc), str(rrd)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        wait_port(web, 30)
        wait_port(grpc, 30)
        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        url = f"http://127.0.0.1:{web}/?url={source}&renderer=webgl"
        with tempfile.TemporaryDirectory() as profile:
            cmd = [
                chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--hide-scrollbars",
                "--no-first-run", "--disable-extensions", f"--user-data-dir={profile}",
                f"--window-size={size.replace('x', ',')}", "--remote-debugging-pipe", url,
            ]  # fmt: skip
            if theme:
                cmd.insert(1, "--force-dark-mode" if theme == "dark" else "--force-light-mode")
            png = capture(cmd, wait_s, tuple(int(x) for x in size.split("x")), max_wait_s)
        out.write_bytes(png)
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)
    print(f"{out}: {out.stat().st_size / 1e3:.0f} kB")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rrd", type=Path, help="the recording (default: a fresh `citlalli run`)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "recording.png")
    ap.add_argument("--wait-s", type=float, default=60.0, help="wait at least (s)")
    ap.add_argument(
        "--max-wait-s", type=float, default=600.0, help="then until the page is still, at most"
    )
    ap.add_argument("--size", default="1600x1000", help="the browser window, WxH")
    ap.add_argument("--theme", choices=["dark", "light"], help="the page's colour scheme")
    a = ap.parse_args(argv)
    # A SIGTERM unwinds (the server and the browser this started are stopped by `finally`).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    with tempfile.TemporaryDirectory() as tmp:
        rrd = a.rrd
        if rrd is None:
            rrd = Path(tmp) / "run.rrd"
            citlalli = find_exe(["citlalli"])
            env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
            subprocess.run([citlalli, "run", "--out", str(rrd)], check=True, env=env)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        screenshot(rrd.resolve(), a.out.resolve(), a.wait_s, a.size, a.theme, a.max_wait_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
