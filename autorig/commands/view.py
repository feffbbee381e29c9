"""``autorig view OUT/``: look at a rig in the browser.

Serves the output folder (or the folder of a given GLB) and the viewer page on
127.0.0.1 at a free port, prints the URL and opens it where a browser exists. The
page (``autorig/viewer/static``, three.js vendored) shows the character with its
textures, the skeleton over it, every clip of the folder's GLBs (``input_pose``
and those ``autorig animate`` wrote there) with play, pause and a time scrubber,
the T-pose, the input pose, and one joint's skin weights as colour.
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "view", help="view a rigged output folder in the browser (skeleton, clips, weights)",
        description="Serve an autorig output folder on 127.0.0.1 and open the three.js viewer: the rigged "
                    "character, its skeleton, its clips (input_pose and every clip autorig animate wrote into "
                    "the folder), the T-pose and per-joint skin weights.")
    p.add_argument("folder", metavar="OUT", help="autorig rig output folder (or a rigged .glb)")
    p.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="print the URL only; do not open a browser")
    p.add_argument("--edit", action="store_true",
                   help="edit the joints in the page and re-rig the folder with them (writes into OUT only; "
                        "the URL carries the token the writes need)")
    p.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    return p


def view_command(path) -> str:
    """The shell command that views ``path``, for the last line of ``rig`` and ``animate``."""
    return f"autorig view {shlex.quote(str(path))}"


def can_open_browser() -> bool:
    """Whether ``webbrowser`` would open a graphical browser rather than a console one or nothing.

    On Linux without a display, Python's webbrowser falls back to text browsers
    (lynx, w3m) that would take over the terminal the server is printing to.
    """
    import webbrowser

    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")) and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        webbrowser.get()
    except webbrowser.Error:
        return False
    return True


def run(args) -> int:
    import threading
    import webbrowser

    from autorig.errors import InputError
    from autorig.viewer.server import make_server, resolve_target, url_of

    try:
        folder, main = resolve_target(args.folder)
        if not 0 <= int(args.port) <= 65535:
            raise InputError(f"--port must be 0..65535, got {args.port}")
        if getattr(args, "edit", False) and not (folder / "report.json").is_file():
            raise InputError(f"{folder}: --edit needs autorig rig's output folder (with its report.json)")
        try:
            srv = make_server(folder, main, "127.0.0.1", args.port, edit=getattr(args, "edit", False),
                              threads=_threads(args))
        except OSError as e:
            raise InputError(f"cannot listen on 127.0.0.1:{args.port}: {e.strerror or e}") from None
    except InputError as e:
        print(f"autorig view: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    url = url_of(srv)
    warm = None
    if srv.editor is not None:
        # the networks load while the page does
        warm = threading.Thread(target=srv.editor.warm_up, daemon=True)
        warm.start()
    print(f"autorig view: {folder / main} at {url}  (Ctrl-C to stop)", flush=True)
    if not args.no_browser and can_open_browser():
        # In a thread: some browsers' launchers block until the window closes.
        threading.Thread(target=_open, args=(webbrowser, url), daemon=True).start()
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        print("autorig view: stopped", flush=True)
    finally:
        srv.server_close()
        if warm is not None:
            # A Ctrl-C while torch is still loading or voxelising: leaving the interpreter with that
            # thread inside C++ code aborts the process ("terminate called without an active
            # exception", exit -6), so let the warm-up end first; it takes seconds.
            warm.join()
    return 0


def _threads(args) -> int:
    """torch threads for the editor's re-rigs: as ``autorig rig`` chooses them."""
    from autorig.commands.rig_folder import thread_count

    return thread_count(args)


def _open(webbrowser, url: str) -> None:
    try:
        webbrowser.open(url)
    except Exception:  # noqa: BLE001 - the URL is printed; a failed launch costs nothing
        pass
