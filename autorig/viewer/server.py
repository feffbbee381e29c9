"""A small HTTP server for the viewer page and one output folder.

URL layout (everything relative, so the page works behind any prefix):

==================  ========================================================
``/``               the page (``static/index.html``)
``/static/...``     the page's own scripts (``static/``)
``/vendor/...``     third-party modules the page imports (``vendor/``: three.js)
``/manifest.json``  which model to show and which files hold more clips;
                    read from the folder on every request, so a clip that
                    ``autorig animate`` writes later appears on reload
``/files/NAME``     a file of the output folder (a GLB and its sidecars)
``POST /api/rig``   edit mode: re-rig the folder with the posted joints
``POST /api/joints`` edit mode: write them as the folder's joints.json
==================  ========================================================

Only files inside the static, vendor and output folders are served; ``..`` and
links that lead outside either are refused.

Every request must name the server itself as its ``Host`` (127.0.0.1 or localhost at its
port): a page on another site that points a DNS name of its own at 127.0.0.1 (DNS
rebinding) sends its own name and is refused. The two writes (``--edit`` only) also need:
the random token printed in the URL, sent back in the ``X-Autorig-Token`` header; no
``Origin``, or the server's own (a cross-site form or fetch carries the other site's);
``Content-Type: application/json``; a ``Content-Length`` of at most :data:`MAX_BODY` bytes;
and a body that :mod:`autorig.viewer.edit` validates. They write into the output folder
only.
"""
from __future__ import annotations

import hmac
import json
import mimetypes
import secrets
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

from autorig.errors import InputError

STATIC = Path(__file__).resolve().parent / "static"
#: Third-party files, unmodified, each with its licence and version (``vendor/three/README.md``).
VENDOR = Path(__file__).resolve().parent / "vendor"
#: The model ``autorig rig`` writes; shown when the folder has it.
MAIN_MODEL = "rigged.glb"
MODEL_SUFFIXES = (".glb", ".gltf")

#: Largest accepted POST body: 22 joints as JSON take about 1.5 KiB.
MAX_BODY = 64 << 10
TOKEN_HEADER = "X-Autorig-Token"

# Module scripts are refused by browsers unless served as JavaScript; the system's
# mimetypes table does not always know .glb or .mjs.
_TYPES = {".js": "text/javascript", ".mjs": "text/javascript", ".html": "text/html; charset=utf-8",
          ".json": "application/json", ".glb": "model/gltf-binary", ".gltf": "model/gltf+json",
          ".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".bin": "application/octet-stream",
          ".css": "text/css", ".md": "text/plain; charset=utf-8", ".wasm": "application/wasm"}


def resolve_target(path: str | Path) -> tuple[Path, str]:
    """``(folder, main model file name)`` for a folder or a model file; raises InputError."""
    p = Path(path)
    if p.is_file():
        if p.suffix.lower() not in MODEL_SUFFIXES:
            raise InputError(f"{p}: not a .glb or .gltf file (give an autorig output folder or a rigged GLB)")
        return p.resolve().parent, p.name
    if not p.exists():
        raise InputError(f"{p}: no such folder")
    if not p.is_dir():
        raise InputError(f"{p}: not a folder")
    if (p / MAIN_MODEL).is_file():
        return p.resolve(), MAIN_MODEL
    models = list_models(p)
    if not models:
        raise InputError(f"{p}: no {MAIN_MODEL} (nor any other .glb) in the folder; run autorig rig first")
    return p.resolve(), models[0]


def list_models(folder: Path) -> list[str]:
    """Model file names directly in ``folder``, sorted (hidden and temporary ones skipped)."""
    return sorted(f.name for f in Path(folder).iterdir()
                  if f.is_file() and f.suffix.lower() in MODEL_SUFFIXES and not f.name.startswith("."))


def manifest(folder: Path, main: str, edit: bool = False) -> dict:
    """What the page loads: the main model, the other models (for their clips), and facts from report.json."""
    folder = Path(folder)
    out = {"title": folder.name, "main": main, "clip_files": [m for m in list_models(folder) if m != main],
           "edit": bool(edit)}
    report = folder / "report.json"
    if report.is_file():
        try:
            r = json.loads(report.read_text())
            out["report"] = {"input": r.get("input"), "vertices": (r.get("mesh") or {}).get("vertices"),
                             "warnings": len(r.get("warnings") or [])}
            sc = r.get("selfcheck")
            if isinstance(sc, dict):
                names = list(r.get("joints") or {})
                conf = (sc.get("checks") or {}).get("confidence") or []
                out["selfcheck"] = {"verdict": sc.get("verdict"), "score": sc.get("score"),
                                    "reasons": list(sc.get("reasons") or []),
                                    "confidence": dict(zip(names, conf)),
                                    "low_confidence_joints": list(sc.get("low_confidence_joints") or [])}
        except (OSError, ValueError, AttributeError):
            pass  # the viewer does without the report's facts
    return out


def _inside(root: Path, rel: str) -> Path | None:
    """``root / rel`` when it is a file that stays inside ``root`` after resolving links."""
    try:
        p = (root / rel).resolve()
        p.relative_to(root.resolve())
    except (ValueError, OSError):
        return None
    return p if p.is_file() else None


class _Handler(BaseHTTPRequestHandler):
    server_version = "autorig-view"
    # Set on the subclass made by make_server.
    folder: Path
    main: str
    editor = None  # autorig.viewer.edit.Editor in edit mode
    token = ""

    def _own_hosts(self) -> set[str]:
        port = self.server.server_address[1]
        return {f"127.0.0.1:{port}", f"localhost:{port}"}

    def _refuse(self, status: HTTPStatus, why: str) -> None:
        self._json({"error": why}, status)

    def do_GET(self) -> None:  # noqa: N802 - http.server's naming
        if self.headers.get("Host", "") not in self._own_hosts():
            return self._refuse(HTTPStatus.FORBIDDEN, "unknown Host")
        self._serve(body=True)

    def do_HEAD(self) -> None:  # noqa: N802
        if self.headers.get("Host", "") not in self._own_hosts():
            self.send_response(HTTPStatus.FORBIDDEN)
            self.end_headers()
            return
        self._serve(body=False)

    def do_POST(self) -> None:  # noqa: N802
        from autorig.viewer.edit import Busy

        path = urlsplit(self.path).path
        hosts = self._own_hosts()
        if self.headers.get("Host", "") not in hosts:
            return self._refuse(HTTPStatus.FORBIDDEN, "unknown Host")
        if self.editor is None:
            return self._refuse(HTTPStatus.METHOD_NOT_ALLOWED, "not in edit mode (autorig view OUT --edit)")
        actions = {"/api/rig": self.editor.rig, "/api/joints": self.editor.save_joints}
        if path not in actions:
            return self._refuse(HTTPStatus.NOT_FOUND, "no such action")
        origin = self.headers.get("Origin")
        if origin is not None and origin not in {f"http://{h}" for h in hosts}:
            return self._refuse(HTTPStatus.FORBIDDEN, "cross-origin request")
        if not hmac.compare_digest(self.headers.get(TOKEN_HEADER, "").encode(), self.token.encode()):
            return self._refuse(HTTPStatus.FORBIDDEN, "missing or wrong token (open the URL autorig view printed)")
        if self.headers.get("Content-Type", "").split(";")[0].strip().lower() != "application/json":
            return self._refuse(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "expected application/json")
        try:
            length = int(self.headers.get("Content-Length", ""))
        except ValueError:
            return self._refuse(HTTPStatus.LENGTH_REQUIRED, "Content-Length required")
        if not 0 < length <= MAX_BODY:
            self.close_connection = True  # the body is not read
            return self._refuse(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"body of {length} bytes; at most {MAX_BODY}")
        try:
            body = json.loads(self.rfile.read(length))
        except (ValueError, UnicodeDecodeError):
            return self._refuse(HTTPStatus.BAD_REQUEST, "the body is not JSON")
        try:
            return self._json(actions[path](body), HTTPStatus.OK)
        except Busy as e:
            return self._refuse(HTTPStatus.CONFLICT, str(e))
        except InputError as e:
            return self._refuse(HTTPStatus.BAD_REQUEST, " ".join(str(e).split()))
        except Exception as e:  # noqa: BLE001 - the page shows it; the old rig stays in place
            return self._refuse(HTTPStatus.INTERNAL_SERVER_ERROR, f"re-rig failed: {type(e).__name__}: {e}")

    def _json(self, obj: dict, status: HTTPStatus) -> None:
        data = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("Content-Type", _TYPES[".json"])
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        try:
            self.wfile.write(data)
        except (BrokenPipeError, ConnectionResetError):
            pass

    def _serve(self, body: bool) -> None:
        path = unquote(urlsplit(self.path).path)
        if path in ("/", "/index.html"):
            return self._file(STATIC / "index.html", body)
        if path == "/manifest.json":
            data = json.dumps(manifest(self.folder, self.main, self.editor is not None)).encode()
            return self._bytes(data, _TYPES[".json"], body)
        if path == "/favicon.ico":
            self.send_response(HTTPStatus.NO_CONTENT)
            self.end_headers()
            return None
        for prefix, root in (("/static/", STATIC), ("/vendor/", VENDOR), ("/files/", self.folder)):
            if path.startswith(prefix):
                f = _inside(root, path[len(prefix):])
                if f is not None:
                    return self._file(f, body)
        self.send_error(HTTPStatus.NOT_FOUND)
        return None

    def _file(self, f: Path, body: bool) -> None:
        try:
            data = f.read_bytes()
        except OSError:
            self.send_error(HTTPStatus.NOT_FOUND)
            return
        ctype = _TYPES.get(f.suffix.lower()) or mimetypes.guess_type(f.name)[0] or "application/octet-stream"
        self._bytes(data, ctype, body)

    def _bytes(self, data: bytes, ctype: str, body: bool) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(data)))
        # The folder changes under the viewer (a rerun, a new clip): never serve stale files.
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        # the page's URL holds the write token: never hand it to anyone in a Referer
        self.send_header("Referrer-Policy", "no-referrer")
        self.end_headers()
        if body:
            try:
                self.wfile.write(data)
            except (BrokenPipeError, ConnectionResetError):
                pass  # the browser went away mid-file: nothing to tell anyone

    def log_message(self, format, *args) -> None:  # noqa: A002 - the base class's signature
        pass  # one line per request would bury the URL the user needs


def make_server(folder: str | Path, main: str = MAIN_MODEL, host: str = "127.0.0.1",
                port: int = 0, edit: bool = False, threads: int | None = None) -> ThreadingHTTPServer:
    """A server for ``folder`` bound to ``host:port`` (0: a free port); call ``serve_forever``.

    ``edit``: accept the editor's writes (:mod:`autorig.viewer.edit`), with a fresh random
    token (``srv.token``, in :func:`url_of`); only on 127.0.0.1."""
    attrs = {"folder": Path(folder).resolve(), "main": str(main)}
    if edit:
        from autorig.viewer.edit import Editor

        if host != "127.0.0.1":
            raise InputError("the editor listens on 127.0.0.1 only")
        attrs.update(editor=Editor(folder, threads=threads), token=secrets.token_urlsafe(24))
    handler = type("Handler", (_Handler,), attrs)
    srv = ThreadingHTTPServer((host, int(port)), handler)
    srv.daemon_threads = True
    srv.token = attrs.get("token", "")
    srv.editor = attrs.get("editor")
    return srv


def url_of(srv: ThreadingHTTPServer) -> str:
    """The page's URL; in edit mode with the write token in its query."""
    host, port = srv.server_address[:2]
    token = getattr(srv, "token", "")
    return f"http://{host}:{port}/" + (f"?token={token}" if token else "")


def serve_in_thread(folder: str | Path, main: str = MAIN_MODEL, edit: bool = False) -> tuple[ThreadingHTTPServer, str]:
    """Start a server on a free port in a daemon thread; returns it (``shutdown()`` stops it) and its URL."""
    srv = make_server(folder, main, edit=edit)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv, url_of(srv)
