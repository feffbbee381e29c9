"""``autorig view``: the server, and the page in a real browser (headless Chromium).

The browser test rigs the demo character (shipped weights), adds a clip with
``autorig animate`` (a BVH written here: a wave of the left arm), serves the folder
with ``autorig view --no-browser`` and drives Chromium over the DevTools protocol:
no console errors, a canvas with the character drawn, two clip times that give
different pictures, and the T-pose, input pose and weight views. Screenshots are
kept in ``$AUTORIG_TEST_ARTEFACTS`` (default: ``<tmp>/autorig-test-artefacts``).

Chromium comes from Debian's ``chromium`` package (``.ci/run`` installs it where it
can); the browser tests skip where no Chromium is found (``$AUTORIG_CHROMIUM``
names one explicitly). The DevTools client is a minimal stdlib websocket client
below, so the test extra needs no websocket package.
"""
from __future__ import annotations

import base64
import io
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest

from _rig_helpers import REPO

BACKGROUND = (0x1F, 0x23, 0x2A)  # viewer.js BACKGROUND


def _env():
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "autorig", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=_env(), timeout=600)


def _chromium() -> str | None:
    for name in (os.environ.get("AUTORIG_CHROMIUM"), "chromium", "chromium-browser", "google-chrome",
                 "google-chrome-stable"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _artefacts() -> Path:
    d = Path(os.environ.get("AUTORIG_TEST_ARTEFACTS", Path(tempfile.gettempdir()) / "autorig-test-artefacts"))
    d.mkdir(parents=True, exist_ok=True)
    return d


# ----------------------------------------------------------------------------------
# A folder to view, and the server
# ----------------------------------------------------------------------------------


def _wave_bvh(path: Path, bind_joints: np.ndarray, root: np.ndarray, frames: int = 30) -> Path:
    """A 1-second clip on the 22-joint skeleton: the left arm swings down and up."""
    from autorig.geometry.rotations import axis_rotation
    from autorig.io.bvh import write_bvh_22
    from autorig.skeleton import JOINT_INDEX

    local = np.tile(np.eye(3), (frames, 22, 1, 1))
    ang = np.radians(70.0) * np.sin(np.linspace(0, np.pi, frames))
    local[:, JOINT_INDEX["LeftArm"]] = axis_rotation("Z", ang)
    local[:, JOINT_INDEX["LeftForeArm"]] = axis_rotation("Y", 0.5 * ang)
    write_bvh_22(path, bind_joints, local, np.tile(root, (frames, 1)), fps=30.0)
    return path


@pytest.fixture(scope="module")
def rig_folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("view")
    out = d / "demo"
    p = _cli("demo", "--character", "procedural", "-o", out, "--no-preview")
    assert p.returncode == 0, p.stderr
    z = np.load(out / "weights.npz")
    bvh = _wave_bvh(d / "wave.bvh", z["bind_joints"], z["bind_joints"][0])
    p = _cli("animate", out / "rigged.glb", bvh, "-o", out / "wave.glb")
    assert p.returncode == 0, p.stderr
    assert f"autorig view {out}" in p.stdout  # animate's last line tells how to see it
    return out


class _ViewProcess:
    """``autorig view --no-browser`` in a child process; ``url`` from its first line."""

    def __init__(self, folder: Path, *args: str):
        # Ctrl-C as in a terminal: a test run started as a background job of a non-interactive
        # shell inherits SIGINT ignored, and Python then never raises KeyboardInterrupt
        self.p = subprocess.Popen([sys.executable, "-m", "autorig", "view", str(folder), "--no-browser", *args],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                                  preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        line = self.p.stdout.readline()
        assert " at http://127.0.0.1:" in line, (line, self.p.stderr.read() if self.p.poll() is not None else "")
        self.url = line.split(" at ", 1)[1].split()[0]

    def stop(self) -> tuple[int, str, str]:
        self.p.send_signal(signal.SIGINT)
        out, err = self.p.communicate(timeout=60)
        return self.p.returncode, out, err


@pytest.fixture(scope="module")
def server(rig_folder):
    v = _ViewProcess(rig_folder)
    yield v
    if v.p.poll() is None:
        v.stop()


def _get(url: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.headers.get("Content-Type", ""), r.read()
    except urllib.error.HTTPError as e:
        return e.code, "", b""


# ----------------------------------------------------------------------------------
# Server and command (no browser needed)
# ----------------------------------------------------------------------------------


def test_server_serves_page_modules_and_folder(server, rig_folder):
    st, ctype, body = _get(server.url)
    assert st == 200 and "text/html" in ctype and b"importmap" in body
    assert b"https://" not in body and b"http://" not in body  # nothing from the network at run time
    st, ctype, body = _get(server.url + "vendor/three/three.module.js")
    assert st == 200 and ctype.startswith("text/javascript") and b"three.core.js" in body
    assert _get(server.url + "static/three/three.module.js")[0] == 404  # third-party files live in vendor/ only
    man = json.loads(_get(server.url + "manifest.json")[2])
    assert man["main"] == "rigged.glb" and man["clip_files"] == ["wave.glb"]
    st, ctype, body = _get(server.url + "files/rigged.glb")
    assert st == 200 and body == (rig_folder / "rigged.glb").read_bytes()
    for bad in ("files/../../etc/passwd", "files/%2e%2e/%2e%2e/etc/passwd", "static/../server.py",
                "vendor/../server.py", "vendor/%2e%2e/static/index.html", "nothing"):
        assert _get(server.url + bad)[0] == 404, bad


def test_every_module_the_page_imports_is_vendored():
    """Walk the import graph from viewer.js through the import map: every file exists, and every
    third-party one lies under vendor/ with its licence and version."""
    import re

    viewer = REPO / "autorig" / "viewer"
    static, vendor = viewer / "static", viewer / "vendor"
    imap = json.loads(re.search(r'<script type="importmap">(.*?)</script>', (static / "index.html").read_text(),
                                re.S).group(1))["imports"]
    todo, seen = [static / "viewer.js"], set()
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        assert f.is_file(), f
        seen.add(f)
        for spec in re.findall(r"""(?:^|\n)\s*(?:import|export)\s[^;]*?from\s*['"]([^'"]+)['"]""", f.read_text()):
            if spec.startswith("."):
                todo.append((f.parent / spec).resolve())
            else:
                key = spec if spec in imap else next(k for k in imap if k.endswith("/") and spec.startswith(k))
                url = imap[key] + spec[len(key):]  # relative to the page, served at /: vendor/ is that folder
                assert url.startswith("./vendor/"), url  # a bare specifier is a third-party module
                todo.append((vendor / url[len("./vendor/"):]).resolve())
    names = {p.name for p in seen}
    assert {"viewer.js", "three.module.js", "three.core.js", "GLTFLoader.js", "OrbitControls.js"} <= names
    assert {p for p in seen if not p.is_relative_to(static.resolve())} <= set(vendor.resolve().rglob("*.js"))
    three = vendor / "three"
    assert (three / "LICENSE").read_text().startswith("The MIT License")
    version = (three / "VERSION").read_text().strip()
    revision = re.search(r"const REVISION = '(\d+)'", (three / "three.core.js").read_text()).group(1)
    assert version.split(".")[1] == revision and version in (three / "README.md").read_text()
    assert not list(static.rglob("three*.js")), "third-party files belong in vendor/"
    size = sum(p.stat().st_size for p in three.rglob("*") if p.is_file())
    assert size < 4 << 20, f"vendored three.js is {size / 2**20:.1f} MiB"


def test_package_data_ships_every_page_and_vendored_file():
    """pyproject's package-data globs cover every file the page needs, so an installed autorig serves them."""
    import fnmatch
    import tomllib

    globs = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["autorig"]
    pkg = REPO / "autorig"
    files = [p.relative_to(pkg).as_posix() for d in ("viewer/static", "viewer/vendor")
             for p in (pkg / d).rglob("*") if p.is_file()]
    assert any(f.startswith("viewer/vendor/three/") for f in files)
    # fnmatch's * also crosses "/", setuptools' does not: compare segment by segment.
    def covered(f):
        return any(len(g.split("/")) == len(f.split("/"))
                   and all(fnmatch.fnmatchcase(a, b) for a, b in zip(f.split("/"), g.split("/"))) for g in globs)
    assert [f for f in files if not covered(f)] == []


def test_view_exits_cleanly_on_ctrl_c(rig_folder):
    v = _ViewProcess(rig_folder)
    assert _get(v.url)[0] == 200
    rc, out, err = v.stop()
    assert rc == 0 and "Traceback" not in err and "stopped" in out


def test_edit_ctrl_c_waits_for_the_warm_up(rig_folder, monkeypatch):
    """Ctrl-C while ``--edit``'s warm-up thread is still inside torch: the command returns only once
    the warm-up has ended. Leaving the interpreter with that thread in C++ code aborted the process
    (exit -6, "terminate called without an active exception") on a loaded CI machine; the timing made
    it rare, so the race is forced here: a warm-up that takes 1.5 s, and a Ctrl-C at once."""
    import argparse
    from http.server import ThreadingHTTPServer

    from autorig.commands import view
    from autorig.viewer.edit import Editor

    ended = []
    monkeypatch.setattr(Editor, "warm_up", lambda self: (time.sleep(1.5), ended.append(True)))

    def interrupted(self, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(ThreadingHTTPServer, "serve_forever", interrupted)
    args = argparse.Namespace(folder=str(rig_folder), port=0, no_browser=True, edit=True, threads=1)
    assert view.run(args) == 0
    assert ended == [True]


@pytest.mark.parametrize("case", ["missing", "empty", "not_model"])
def test_view_bad_input_is_one_line(tmp_path, case):
    target = {"missing": tmp_path / "nope", "empty": tmp_path, "not_model": tmp_path / "x.txt"}[case]
    if case == "not_model":
        target.write_text("hello")
    p = _cli("view", target, "--no-browser")
    assert p.returncode == 1
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert p.stderr.startswith("autorig view: error:")


# ----------------------------------------------------------------------------------
# The page in Chromium
# ----------------------------------------------------------------------------------


class _WebSocket:
    """The client side of RFC 6455, as much as the DevTools protocol needs (text frames)."""

    def __init__(self, url: str, timeout: float = 60.0):
        u = urlsplit(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("websocket handshake: connection closed")
            head += chunk
        head, self.buf = head.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"websocket handshake refused: {head[:200]!r}")

    def _exact(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise ConnectionError("websocket closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def send(self, text: str) -> None:
        data = text.encode()
        n = len(data)
        head = bytearray([0x81])
        if n < 126:
            head.append(0x80 | n)
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        masked = (np.frombuffer(data, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), n)).tobytes()
        self.sock.sendall(bytes(head) + mask + masked)

    def recv(self) -> str:
        parts = []
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            payload = self._exact(n)
            op = b0 & 0x0F
            if op == 0x8:
                raise ConnectionError("websocket closed by the browser")
            if op == 0x9:  # ping: answer, keep reading
                self.sock.sendall(bytes([0x8A, 0x80 | len(payload)]) + b"\0\0\0\0" + payload)
                continue
            if op in (0x0, 0x1, 0x2):
                parts.append(payload)
                if b0 & 0x80:
                    return b"".join(parts).decode()

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class _Browser:
    """Headless Chromium with one page, driven over the DevTools protocol."""

    def __init__(self, exe: str, width: int = 960, height: int = 720, extra_args: tuple[str, ...] = ()):
        self.profile = tempfile.mkdtemp(prefix="autorig-chromium-")
        # The flags keep Chromium off the network (this machine has none) and give it a
        # software WebGL (SwiftShader) where there is no GPU.
        self.proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--disable-extensions", "--disable-default-apps", "--mute-audio",
             f"--user-data-dir={self.profile}", f"--window-size={width},{height}", "--remote-debugging-port=0",
             "--remote-allow-origins=*", *extra_args, "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self.profile) / "DevToolsActivePort"
        t0 = time.monotonic()
        while not (port_file.is_file() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() - t0 > 60:
                self.close()
                raise RuntimeError("chromium did not start its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = []
        while not [t for t in targets if t.get("type") == "page"]:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                targets = json.loads(r.read())
            time.sleep(0.1)
        page = next(t for t in targets if t.get("type") == "page")
        self.ws = _WebSocket(page["webSocketDebuggerUrl"])
        self.next_id = 0
        self.console: list[str] = []  # errors: console.error, uncaught exceptions, failed loads
        for m in ("Runtime.enable", "Log.enable", "Page.enable"):
            self.call(m)

    def _event(self, msg: dict) -> None:
        m, p = msg.get("method"), msg.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            self.console.append("console.error: " + " ".join(str(a.get("value", a.get("description", "")))
                                                             for a in p.get("args", [])))
        elif m == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            self.console.append("exception: " + str(d.get("exception", {}).get("description") or d.get("text")))
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            self.console.append(f"log: {e.get('text')} {e.get('url', '')}")

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        mid = self.next_id
        self.ws.send(json.dumps({"id": mid, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == mid:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self._event(msg)

    def js(self, expr: str):
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr}: {r['exceptionDetails'].get('exception', {}).get('description')}")
        return r.get("result", {}).get("value")

    def wait_for(self, expr: str, timeout: float = 90.0):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            try:
                v = self.js(expr)
            except RuntimeError as e:
                # a poll in flight while the page reloads (the re-rig does) is answered with an error
                # about the old document; the new one is polled next time round
                if "navigated or closed" not in str(e) and "Cannot find context" not in str(e):
                    raise
                v = None
            if v:
                return v
            time.sleep(0.2)
        raise TimeoutError(f"{expr} still false after {timeout:.0f} s; console: {self.console}")

    def screenshot(self) -> np.ndarray:
        """(H, W, 3) uint8 of the page."""
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))

    def close(self) -> None:
        if getattr(self, "ws", None):
            self.ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium here (Debian: apt-get install chromium; or set AUTORIG_CHROMIUM)")
    b = _Browser(exe)
    try:
        yield b
    finally:
        b.close()


def _open(b: _Browser, url: str) -> _Browser:
    b.console.clear()
    b.call("Page.navigate", url=url)
    b.wait_for("window.autorigViewer && (window.autorigViewer.ready || window.autorigViewer.error)")
    return b


@pytest.fixture(scope="module")
def page(browser, server):
    return _open(browser, server.url)


def _save(img: np.ndarray, name: str) -> Path:
    from PIL import Image

    p = _artefacts() / name
    Image.fromarray(img).save(p)
    return p


def _drawn(img: np.ndarray) -> np.ndarray:
    """Mask of pixels that are not the background (the bar and the info line excluded by the caller)."""
    return np.abs(img.astype(int) - np.array(BACKGROUND)).sum(-1) > 30


def _canvas_rows(img: np.ndarray) -> np.ndarray:
    # The control bar covers the top ~40 px and the info line the bottom ~30 px.
    return img[60:-40]


def test_page_loads_without_console_errors(page):
    assert page.js("window.autorigViewer.error") is None
    assert page.js("window.autorigViewer.ready") is True
    assert page.js("window.autorigViewer.clips") == ["input_pose", "wave"]
    assert len(page.js("window.autorigViewer.joints")) == 22
    assert page.js("document.querySelector('canvas') !== null")
    assert page.console == []


def test_canvas_shows_the_character(page):
    page.js("window.autorigViewer.setMode('input')")
    img = page.screenshot()
    _save(img, "viewer-input-pose.png")
    frac = _drawn(_canvas_rows(img)).mean()
    # The character, its skeleton and the grid cover part of the view, not all of it.
    assert 0.03 < frac < 0.8, frac
    page.js("window.autorigViewer.showSkeleton(false)")
    no_skel = page.screenshot()
    page.js("window.autorigViewer.showSkeleton(true)")
    # The skeleton overlay is drawn: hiding it changes pixels.
    assert (np.abs(no_skel.astype(int) - img.astype(int)).sum(-1) > 30).sum() > 200
    assert page.console == []


def test_clip_times_give_different_pictures(page):
    page.js("window.autorigViewer.selectClip('wave')")
    d = page.js("window.autorigViewer.duration()")
    assert d > 0.5
    page.js("window.autorigViewer.setTime(0)")
    a = page.screenshot()
    page.js(f"window.autorigViewer.setTime({d / 2})")
    b = page.screenshot()
    _save(a, "viewer-wave-t0.png")
    _save(b, "viewer-wave-mid.png")
    changed = (np.abs(a.astype(int) - b.astype(int)).sum(-1) > 30).mean()
    assert changed > 0.002, changed
    page.js("window.autorigViewer.setTime(0)")
    again = page.screenshot()
    # The same time gives the same picture (the bar's widgets may repaint by a grey level).
    np.testing.assert_array_equal(_canvas_rows(again), _canvas_rows(a))
    assert page.console == []


def test_tpose_and_weight_views(page):
    page.js("window.autorigViewer.setMode('input')")
    posed = page.screenshot()
    page.js("window.autorigViewer.setMode('tpose')")
    tpose = page.screenshot()
    _save(tpose, "viewer-tpose.png")
    assert (np.abs(posed.astype(int) - tpose.astype(int)).sum(-1) > 30).mean() > 0.005
    page.js("window.autorigViewer.setWeightJoint('LeftArm')")
    w = page.screenshot()
    _save(w, "viewer-weights-LeftArm.png")
    # Red-dominant pixels appear where LeftArm has weight (the grey material has none).
    red = (w[..., 0].astype(int) - w[..., 2].astype(int) > 80).sum()
    assert red > 200, red
    page.js("window.autorigViewer.setWeightJoint('')")
    assert page.console == []


def test_verdict_and_low_confidence_joints(page, browser, rig_folder, tmp_path):
    """The self-check's verdict is on the page, and joints of low confidence have their own colour.

    (After the tests on ``page``: the second half moves the shared browser.)"""
    sc = json.loads((rig_folder / "report.json").read_text())["selfcheck"]
    assert page.js("window.autorigViewer.verdict") == sc["verdict"]
    assert page.js("document.getElementById('verdict').textContent") == f"{sc['verdict']} ({sc['score']:.2f})"
    assert page.js("window.autorigViewer.lowConfidenceJoints") == sc["low_confidence_joints"]
    # the same rig with a report that doubts two joints
    folder = tmp_path / "doubt"
    shutil.copytree(rig_folder, folder)
    rep = json.loads((folder / "report.json").read_text())
    rep["selfcheck"].update(verdict="check", score=0.31, reasons=["min_confidence=0.05"],
                            low_confidence_joints=["LeftHand", "RightFoot"])
    (folder / "report.json").write_text(json.dumps(rep))
    v = _ViewProcess(folder)
    try:
        _open(browser, v.url)
        assert browser.js("window.autorigViewer.error") is None
        assert browser.js("window.autorigViewer.verdict") == "check"
        assert browser.js("document.getElementById('verdict').className") == "verdict-check"
        assert "min_confidence=0.05" in browser.js("document.getElementById('verdict').title")
        assert sorted(browser.js("window.autorigViewer.lowConfidenceJoints")) == ["LeftHand", "RightFoot"]
        low = {browser.js(f"window.autorigViewer.dotColour('{n}')") for n in ("LeftHand", "RightFoot")}
        assert low == {"#b04cff"} and browser.js("window.autorigViewer.dotColour('Hips')") == "#ffb13b"
        browser.js("window.autorigViewer.setWeightJoint('LeftHand')")      # the shown joint is red ...
        assert browser.js("window.autorigViewer.dotColour('LeftHand')") == "#ff3030"
        browser.js("window.autorigViewer.setWeightJoint('')")              # ... and violet again after
        assert browser.js("window.autorigViewer.dotColour('LeftHand')") == "#b04cff"
        assert browser.console == []
    finally:
        v.stop()


def test_an_animated_glb_alone(browser, rig_folder):
    """``autorig view wave.glb``: the animate output is the model; the folder's other GLB adds clips.

    (After the tests on ``page``: it moves the shared browser.)"""
    v = _ViewProcess(rig_folder / "wave.glb")
    try:
        _open(browser, v.url)
        assert browser.js("window.autorigViewer.error") is None
        assert browser.js("window.autorigViewer.main") == "wave.glb"
        assert "wave" in browser.js("window.autorigViewer.clips")
        assert browser.js("document.querySelector('input[name=mode][value=input]').disabled") is True
        browser.js("window.autorigViewer.setMode('tpose')")
        assert browser.console == []
    finally:
        v.stop()


def test_textures_of_the_rig_are_shown(browser, tmp_path):
    """A textured, three-material input: rigged.glb keeps its look and the page draws it.

    (Runs last: it moves the shared browser to another folder.)"""
    from _look_fixtures import textured_parts, write_textured_gltf

    parts, mats, images, _ = textured_parts(2000)
    src = write_textured_gltf(tmp_path / "textured.glb", parts, mats, images)
    out = tmp_path / "out"
    p = _cli("rig", src, "-o", out, "--no-preview")
    assert p.returncode == 0, p.stderr
    v = _ViewProcess(out)
    try:
        _open(browser, v.url)
        assert browser.js("window.autorigViewer.error") is None
        assert browser.js("window.autorigViewer.textured") >= 1
        browser.js("window.autorigViewer.setMode('input')")
        img = browser.screenshot()
        _save(img, "viewer-textured.png")
        c = _canvas_rows(img).astype(int)
        # The fixture's textures are colour noise: saturated pixels the grey default material never gives.
        saturated = ((c.max(-1) - c.min(-1)) > 60).mean()
        assert saturated > 0.005, saturated
        browser.js("window.autorigViewer.setWeightJoint('Head')")
        browser.js("window.autorigViewer.setWeightJoint('')")
        assert browser.console == []
    finally:
        v.stop()



@pytest.fixture(scope="module")
def compressed_rigs(tmp_path_factory):
    """The textured character rigged three times: plain, --compress draco, --compress meshopt."""
    from _look_fixtures import textured_parts, write_textured_gltf

    d = tmp_path_factory.mktemp("compressed")
    parts, mats, images, _ = textured_parts(2000)
    src = write_textured_gltf(d / "textured.glb", parts, mats, images)
    out = {}
    for method in ("plain", "draco", "meshopt"):
        out[method] = d / method
        extra = [] if method == "plain" else ["--compress", method]
        p = _cli("rig", src, "-o", out[method], "--no-preview", "--format", "glb,json", *extra)
        assert p.returncode == 0, p.stderr
    return out


def _page_state(browser, folder: Path) -> dict:
    v = _ViewProcess(folder)
    try:
        _open(browser, v.url)
        assert browser.js("window.autorigViewer.error") is None
        browser.js("window.autorigViewer.setMode('input')")
        state = {"box": np.array(browser.js("window.autorigViewer.skinnedBox()")),
                 "bones": np.array(browser.js("window.autorigViewer.bonePositions()")),
                 "textured": browser.js("window.autorigViewer.textured"),
                 "image": _canvas_rows(browser.screenshot()).astype(int), "console": list(browser.console)}
    finally:
        v.stop()
    return state


@pytest.mark.parametrize("method", ["draco", "meshopt"])
def test_a_compressed_rig_loads_in_three_js(browser, compressed_rigs, method):
    """rigged.glb written with --compress is decoded by three.js (DRACOLoader, MeshoptDecoder,
    vendored) and drawn as the plain rig is: the same joints, the same skinned extent within
    1e-3 of the height, the same picture but for a few edge pixels.

    (Moves the shared browser to other folders.)"""
    plain = _page_state(browser, compressed_rigs["plain"])
    packed = _page_state(browser, compressed_rigs[method])
    assert packed["console"] == [] and plain["console"] == []
    assert packed["textured"] == plain["textured"] >= 1
    h = plain["box"][1, 1] - plain["box"][0, 1]
    assert h > 0.5  # a character in metres
    assert np.abs(packed["bones"] - plain["bones"]).max() <= 1e-5 * h
    assert np.abs(packed["box"] - plain["box"]).max() <= 1e-3 * h
    differ = (np.abs(packed["image"] - plain["image"]).sum(-1) > 60).mean()
    _save(packed["image"].astype(np.uint8), f"viewer-{method}.png")
    assert differ < 0.002, differ


def _drag(b: _Browser, start, end, steps: int = 8) -> None:
    """A left-button drag from ``start`` to ``end`` (CSS pixels) as real input events."""
    x0, y0 = start
    x1, y1 = end
    b.call("Input.dispatchMouseEvent", type="mouseMoved", x=x0, y=y0)
    b.call("Input.dispatchMouseEvent", type="mousePressed", x=x0, y=y0, button="left", buttons=1, clickCount=1)
    for t in np.linspace(0, 1, steps + 1)[1:]:
        b.call("Input.dispatchMouseEvent", type="mouseMoved", x=x0 + t * (x1 - x0), y=y0 + t * (y1 - y0),
               button="left", buttons=1)
    b.call("Input.dispatchMouseEvent", type="mouseReleased", x=x1, y=y1, button="left", buttons=0, clickCount=1)


def test_edit_drag_a_joint_and_rerig(browser, rig_folder, tmp_path):
    """``autorig view OUT --edit``: drag an elbow onto the arm, mirror a hand, undo, re-rig; the new
    rigged.glb has the elbow where it was dropped and the page shows it without errors.

    (After the other page tests: it moves the shared browser, and works on a copy of the folder.)"""
    import trimesh

    folder = tmp_path / "edit"
    shutil.copytree(rig_folder, folder)
    v = _ViewProcess(folder, "--edit")
    try:
        assert "?token=" in v.url
        _open(browser, v.url)
        assert browser.js("window.autorigViewer.error") is None, browser.console
        ed = "window.autorigViewer.edit"
        names = browser.js(f"{ed}.names")
        auto = np.array(browser.js(f"{ed}.joints()"))
        H = float(json.loads((folder / "report.json").read_text())["mesh"]["height"])
        # the page's joints are the rig's: the bones of rigged.glb in its input pose
        np.testing.assert_allclose(np.array(browser.js("window.autorigViewer.bonePositions()")), auto,
                                   atol=1e-4 * H)
        _save(browser.screenshot(), "viewer-edit-before.png")

        # drag the left elbow down its forearm, most of the way to the wrist
        i = names.index("LeftForeArm")
        x, y = browser.js(f"{ed}.screenOf('LeftForeArm')")
        hx, hy = browser.js(f"{ed}.screenOf('LeftHand')")
        target = (x + 0.6 * (hx - x), y + 0.6 * (hy - y))
        hits = np.array(browser.js(f"{ed}.hitsAt({target[0]}, {target[1]})"))
        assert len(hits) >= 2  # the cursor is over the forearm
        _drag(browser, (x, y), target)
        assert browser.js(f"{ed}.selected()") == "LeftForeArm"
        moved = np.array(browser.js(f"{ed}.joints()"))
        dropped = moved[i]
        assert np.linalg.norm(dropped - auto[i]) > 0.01 * H
        others = [k for k in range(len(names)) if k != i]
        np.testing.assert_allclose(moved[others], auto[others])  # mirror off: nothing else moved
        # its depth is the middle of the forearm's cross-section under the cursor: half way between
        # where the view ray enters and leaves it, inside the arm
        np.testing.assert_allclose(dropped, 0.5 * (hits[0] + hits[1]), atol=1e-6 * H)
        mesh = trimesh.load(folder / "input.obj", process=False, force="mesh")
        assert mesh.contains(dropped[None])[0]

        # mirror: the right hand moves with the left, by the mirror image of the move
        browser.js(f"{ed}.setMirror(true)")
        hx, hy = browser.js(f"{ed}.screenOf('LeftHand')")
        _drag(browser, (hx, hy), (hx + 25, hy - 10))  # out to the side and up
        m2 = np.array(browser.js(f"{ed}.joints()"))
        dl = m2[names.index("LeftHand")] - moved[names.index("LeftHand")]
        dr = m2[names.index("RightHand")] - moved[names.index("RightHand")]
        assert np.linalg.norm(dl) > 0.005 * H and np.linalg.norm(dr) == pytest.approx(np.linalg.norm(dl), rel=1e-6)
        up = auto[names.index("Neck")] - auto[names.index("Hips")]
        up /= np.linalg.norm(up)
        assert abs(np.dot(dr - dl, up)) < 1e-6 * H  # the mirror plane holds the spine: height along it is kept
        assert np.linalg.norm(dr - dl) > 0.5 * np.linalg.norm(dl)  # and the move across it is turned round
        browser.js(f"{ed}.setMirror(false)")
        # undo takes the hands back, redo repeats, undo again; reset is the automatic rig
        browser.js(f"{ed}.undo()")
        np.testing.assert_allclose(np.array(browser.js(f"{ed}.joints()")), moved)
        browser.js(f"{ed}.redo()")
        np.testing.assert_allclose(np.array(browser.js(f"{ed}.joints()")), m2)
        browser.js(f"{ed}.undo()")
        browser.js(f"{ed}.reset()")
        np.testing.assert_allclose(np.array(browser.js(f"{ed}.joints()")), auto)
        browser.js(f"{ed}.undo()")
        np.testing.assert_allclose(np.array(browser.js(f"{ed}.joints()")), moved)

        # a write without the token is refused, from the page's own origin too
        before = (folder / "report.json").read_bytes()
        st = browser.js("fetch('api/rig', {method: 'POST', headers: {'Content-Type': 'application/json'}, "
                        "body: JSON.stringify({joints: {}})}).then((r) => r.status)")
        assert st == 403 and (folder / "report.json").read_bytes() == before
        browser.console.clear()  # the browser logs the refused request as a failed load

        # re-rig: the server writes the folder, the page reloads it
        browser.js("window.__before_rerig = true")
        browser.js("document.getElementById('rerig').click()")
        browser.wait_for("!window.__before_rerig && window.autorigViewer && "
                         "(window.autorigViewer.ready || window.autorigViewer.error)", timeout=120)
        assert browser.js("window.autorigViewer.error") is None
        rep = json.loads((folder / "report.json").read_text())
        assert rep["given_joints"]["names"] == names and rep["given_joints"]["source"] == "viewer"
        new_bones = np.array(browser.js("window.autorigViewer.bonePositions()"))
        assert np.linalg.norm(new_bones[i] - dropped) < 0.01 * H  # rigged.glb, as the page loads it
        np.testing.assert_allclose(rep["joints"]["LeftForeArm"]["posed"], dropped, atol=1e-5 * H)
        np.testing.assert_allclose(np.array(browser.js(f"{ed}.automatic()")), auto, atol=1e-5 * H)  # reset target
        assert "wave" in browser.js("window.autorigViewer.clips")  # the folder's clips are still there
        _save(browser.screenshot(), "viewer-edit-after.png")
        assert browser.console == []

        # save joints.json: a --joints file in the input's coordinates
        assert browser.js(f"{ed}.saveJoints().then((a) => a.path)") == "joints.json"
        saved = json.loads((folder / "joints.json").read_text())
        np.testing.assert_allclose(saved["LeftForeArm"], dropped, atol=1e-5 * H)  # the demo's file is Y up
    finally:
        v.stop()


class _ForeignSite:
    """Another web site on this machine (its own port, so another origin): it serves ``page`` at /."""

    def __init__(self, page: str):
        import threading
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        data = page.encode()

        class H(BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802
                self.send_response(200)
                self.send_header("Content-Type", "text/html; charset=utf-8")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *a):
                pass

        self.srv = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.url = f"http://127.0.0.1:{self.srv.server_address[1]}/"
        threading.Thread(target=self.srv.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.srv.shutdown()
        self.srv.server_close()


def test_edit_refuses_cross_site_and_rebound_pages(rig_folder, tmp_path):
    """What a hostile page in the user's browser can try against ``autorig view --edit``, in Chromium
    itself (the browser's own Origin and Host headers, preflights and form posts, not hand-made ones):

    - another site (another port of 127.0.0.1, so another origin) that knows the write token:
      a CORS fetch with the token header (its preflight is not answered, so the POST is never sent),
      a no-cors fetch (no custom header can ride on it), and a plain form post: all refused;
    - DNS rebinding: a name the attacker controls resolving to 127.0.0.1 (Chromium's host resolver
      rules stand in for the attacker's DNS), so the attacker's page is same-origin with the server
      under its own name: the page itself and a same-origin POST with the token are refused (Host).

    Nothing in the folder changes."""
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium here (Debian: apt-get install chromium; or set AUTORIG_CHROMIUM)")
    folder = tmp_path / "edit"
    shutil.copytree(rig_folder, folder)
    snapshot = {f.name: f.read_bytes() for f in folder.iterdir() if f.is_file()}
    v = _ViewProcess(folder, "--edit")
    port = urlsplit(v.url).port
    token = v.url.split("?token=", 1)[1]
    api = f"http://127.0.0.1:{port}/api/rig"
    body = json.dumps({"joints": {}})
    site = _ForeignSite(f"""<!doctype html><title>elsewhere</title>
<form id="f" method="post" action="{api}" enctype="text/plain"><input name='{{"joints":{{}},"x":"' value='"}}'></form>""")
    b = _Browser(exe, extra_args=("--host-resolver-rules=MAP rebind.test 127.0.0.1",))
    try:
        b.call("Page.navigate", url=site.url)
        b.wait_for("document.readyState === 'complete' && document.title === 'elsewhere'")
        # a CORS fetch with the token: the preflight (OPTIONS) gets no CORS answer, so the browser rejects
        # the fetch without sending the POST
        r = b.js(f"fetch('{api}', {{method: 'POST', headers: {{'Content-Type': 'application/json', "
                 f"'X-Autorig-Token': '{token}'}}, body: '{body}'}}).then((r) => 'sent ' + r.status, (e) => 'rejected')")
        assert r == "rejected"
        # a no-cors fetch reaches the server (the browser cannot read the answer): Origin is the other site's
        assert b.js(f"fetch('{api}', {{method: 'POST', mode: 'no-cors', headers: {{'Content-Type': 'text/plain'}}, "
                    f"body: '{body}'}}).then((r) => r.type)") == "opaque"
        # a form post navigates to the server's answer: the refusal
        b.js("document.getElementById('f').submit()")
        b.wait_for(f"location.port === '{port}' && document.readyState === 'complete'")
        assert "cross-origin request" in b.js("document.body.innerText")

        # DNS rebinding: the page under the attacker's name is refused, and so is its same-origin POST
        rebound = f"http://rebind.test:{port}"
        b.call("Page.navigate", url=f"{rebound}/?token={token}")
        b.wait_for(f"location.host === 'rebind.test:{port}' && document.readyState === 'complete'")
        assert "unknown Host" in b.js("document.body.innerText")
        assert b.js("typeof window.autorigViewer") == "undefined"
        st = b.js(f"fetch('{rebound}/api/rig', {{method: 'POST', headers: {{'Content-Type': 'application/json', "
                  f"'X-Autorig-Token': '{token}'}}, body: '{body}'}}).then((r) => r.status)")
        assert st == 403
        assert b.js(f"fetch('{rebound}/files/report.json').then((r) => r.status)") == 403  # nothing can be read
    finally:
        b.close()
        site.close()
        code, out, err = v.stop()
    assert code == 0, err
    after = {f.name: f.read_bytes() for f in folder.iterdir() if f.is_file()}
    assert after == snapshot
