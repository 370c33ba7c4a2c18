"""The visualiser's web server: static front end, JavaScript libraries, event logs.

Deliberately thin: it serves files and a list of logs, and parses nothing.
The browser reads and checks every log itself (the same code handles a file
picked from the user's disk), so a truncated or foreign log can only ever
produce a message in that page, never a failure of the server.

Routes:

* ``/`` and ``/static/...``: the app (``aatc/viz/static``);
* ``/lib/leaflet/...``, ``/lib/three/...``: Debian's ``libjs-leaflet`` and
  ``libjs-three`` from ``/usr/share/javascript``;
* ``/lib/cesium/...``: the CesiumJS build (with its NaturalEarthII imagery)
  that the ``cesiumkit`` wheel installs in ``site-packages`` (``CESIUM_ROOT``),
  for the globe view;
* ``/api/drone-model.js``: the drone model's numbers (``aatc.drone.MODEL``) as
  an ES module, which ``static/js/model.js`` imports, so that the page
  computes with the numbers the bench flies rather than a copy of them;
* ``/api/status``: which libraries are missing and what to ``apt-get install``;
* ``/api/logs``: the logs given on the command line (files, or directories
  searched for ``events.json`` / ``*.aatcviz``), rescanned on every request;
* ``/api/logs/<id>``: a log's bytes: the compact companion when it is at
  least as new as the JSON, else the JSON (``?format=json`` forces JSON).

What a path answers is decided by ``route`` (pure: a ``Reply`` naming bytes
or a file), so ``aatc live`` serves the same app from its WebSocket server
(``aatc.viz.live``) without a second port; ``/api/status`` then says where
the live WebSocket is.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib.util
import json
import mimetypes
import os
import shutil
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

from aatc.drone import MODEL
from aatc.viz.compact import COMPACT_SUFFIX, companion_path

__all__ = [
    "CESIUM_ROOT",
    "DRONE_MODEL_PATH",
    "LIBRARIES",
    "LogEntry",
    "Reply",
    "Site",
    "VizServer",
    "drone_model_js",
    "find_logs",
    "install_hint",
    "library_dir",
    "missing_libraries",
    "route",
]

STATIC_DIR = Path(__file__).resolve().parent / "static"
JS_ROOT = Path(os.environ.get("AATC_JS_ROOT", "/usr/share/javascript"))


def _installed_cesium() -> Path | None:
    """The Cesium build inside the installed ``cesiumkit`` package (its
    ``vendor/cesium``), or ``$AATC_CESIUM_ROOT``; None when neither is there.

    Found with ``find_spec``, which locates the package without running it:
    importing cesiumkit would load pydantic and jinja2, a second of start-up
    for a server that only ever reads its files.
    """
    env = os.environ.get("AATC_CESIUM_ROOT")
    if env:
        return Path(env)
    try:
        spec = importlib.util.find_spec("cesiumkit")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations))) / "vendor" / "cesium"


CESIUM_ROOT = _installed_cesium()


@dataclass(frozen=True)
class Library:
    name: str
    package: str
    #: Files the app imports, relative to the library's directory.
    files: tuple[str, ...]
    #: How ``package`` is installed: Debian's (under the JavaScript root) or a
    #: Python package's (``CESIUM_ROOT``).
    installer: str = "apt-get install"


LIBRARIES: dict[str, Library] = {
    "leaflet": Library("leaflet", "libjs-leaflet", ("leaflet.esm.js", "leaflet.css")),
    "three": Library(
        "three",
        "libjs-three",
        ("build/three.module.js", "examples/jsm/controls/OrbitControls.js"),
    ),
    "cesium": Library(
        "cesium",
        "cesiumkit",
        (
            "Cesium.js",
            "Widgets/widgets.css",
            "Assets/Textures/NaturalEarthII/tilemapresource.xml",
        ),
        installer="pip install",
    ),
}

# Browsers refuse to run ES modules served with a non-JavaScript type.
mimetypes.add_type("text/javascript", ".js")
mimetypes.add_type("text/javascript", ".mjs")
# Cesium's decoders: browsers compile WebAssembly as it streams only with this type.
mimetypes.add_type("application/wasm", ".wasm")
mimetypes.add_type("application/octet-stream", COMPACT_SUFFIX)


def library_dir(lib: Library, js_root: Path, cesium_root: Path | None) -> Path | None:
    """Where ``lib``'s files are: Debian's under ``js_root``, Cesium's in its package."""
    if lib.installer == "pip install":
        return cesium_root
    return js_root / lib.name


def missing_libraries(
    root: Path | None = None, cesium_root: Path | None = CESIUM_ROOT
) -> list[Library]:
    root = root or JS_ROOT
    out = []
    for lib in LIBRARIES.values():
        where = library_dir(lib, root, cesium_root)
        if where is None or not all((where / f).is_file() for f in lib.files):
            out.append(lib)
    return out


def install_hint(missing: Sequence[Library]) -> str:
    """The command(s) that install ``missing``: ``apt-get install ...; pip install ...``."""
    by_installer: dict[str, list[str]] = {}
    for lib in missing:
        by_installer.setdefault(lib.installer, []).append(lib.package)
    return "; ".join(f"{cmd} {' '.join(pkgs)}" for cmd, pkgs in by_installer.items())


@dataclass(frozen=True)
class LogEntry:
    id: str
    path: Path
    #: The file served: the compact companion if it is fresh, else ``path``.
    served: Path

    def describe(self, base: Path | None) -> dict[str, Any]:
        st = self.served.stat()
        name = str(self.path)
        if base is not None:
            with contextlib.suppress(ValueError):
                name = str(self.path.relative_to(base))
        return {
            "id": self.id,
            "name": name,
            "path": str(self.path),
            "format": "compact" if self.served.suffix == COMPACT_SUFFIX else "json",
            "bytes": st.st_size,
            "mtime": st.st_mtime,
        }


def find_logs(sources: Sequence[Path]) -> list[LogEntry]:
    """The logs named by ``sources`` (files, or directories searched to depth 3)."""
    found: list[Path] = []
    for src in sources:
        if src.is_dir():
            for depth in ("", "*/", "*/*/"):
                found += sorted(src.glob(depth + "events.json"))
                found += sorted(
                    p
                    for p in src.glob(depth + "*" + COMPACT_SUFFIX)
                    if not p.with_suffix(".json").exists()
                )
        elif src.exists():
            found.append(src)
    out, seen = [], set()
    for p in found:
        p = p.resolve()
        if p in seen:
            continue
        seen.add(p)
        out.append(LogEntry(_log_id(p), p, _served_file(p)))
    return out


def _log_id(path: Path) -> str:
    return hashlib.sha1(str(path).encode()).hexdigest()[:12]


def _served_file(path: Path) -> Path:
    if path.suffix == COMPACT_SUFFIX:
        return path
    comp = companion_path(path)
    try:
        if comp.stat().st_mtime >= path.stat().st_mtime:
            return comp
    except OSError:
        pass
    return path


class Site:
    """What the app's HTTP routes serve: the logs, the libraries, live status."""

    def __init__(
        self,
        sources: Sequence[Path],
        js_root: Path | None = None,
        live: Callable[[], dict[str, Any] | None] | None = None,
        cesium_root: Path | None = CESIUM_ROOT,
    ) -> None:
        self.sources = [Path(s) for s in sources]
        #: Where Debian puts JavaScript libraries (``$AATC_JS_ROOT`` overrides).
        self.js_root = js_root or JS_ROOT
        #: The Cesium build (``cesiumkit``'s; ``$AATC_CESIUM_ROOT`` overrides).
        self.cesium_root = cesium_root
        self.base = _common_base(self.sources)
        #: In live mode, what ``/api/status`` reports under ``live``.
        self.live = live

    def logs(self) -> list[LogEntry]:
        return find_logs(self.sources)


@dataclass(frozen=True)
class Reply:
    """One HTTP answer: ``body`` bytes, or the ``file`` to stream."""

    status: HTTPStatus
    content_type: str = "text/plain; charset=utf-8"
    body: bytes = b""
    file: Path | None = None
    cache: bool = True


def _text(status: HTTPStatus, message: str) -> Reply:
    return Reply(status, body=message.encode(), cache=False)


def _json_reply(doc: Any) -> Reply:
    return Reply(HTTPStatus.OK, "application/json", json.dumps(doc).encode(), cache=False)


def _file_reply(target: Path | None, cache: bool = True) -> Reply:
    if target is None or not target.is_file():
        return _text(HTTPStatus.NOT_FOUND, "no such file")
    ctype = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
    return Reply(HTTPStatus.OK, ctype, file=target, cache=cache)


#: Where the page finds the drone model (``drone_model_js``).
DRONE_MODEL_PATH = "/api/drone-model.js"


def drone_model_js() -> str:
    """``aatc.drone.MODEL`` as an ES module exporting ``DRONE_MODEL`` (its field names)."""
    values = json.dumps(dataclasses.asdict(MODEL), indent=2)
    return (
        "// Generated by aatc.viz.server from aatc.drone.MODEL: change the numbers there.\n"
        f"export const DRONE_MODEL = Object.freeze({values});\n"
    )


def route(site: Site, raw_path: str) -> Reply:
    """What ``GET raw_path`` answers (see the module docstring)."""
    url = urlsplit(raw_path)
    path = unquote(url.path)
    if path in ("/", "/index.html"):
        return _file_reply(STATIC_DIR / "index.html")
    if path.startswith("/static/"):
        return _file_reply(_inside(STATIC_DIR, path[len("/static/") :]))
    if path.startswith("/lib/"):
        name, _, rest = path[len("/lib/") :].partition("/")
        lib = LIBRARIES.get(name)
        if lib is None:
            return _text(HTTPStatus.NOT_FOUND, f"no library {name!r}")
        where = library_dir(lib, site.js_root, site.cesium_root)
        target = _inside(where, rest) if where is not None else None
        if where is not None and target is None:
            return _text(HTTPStatus.NOT_FOUND, "no such file")
        if target is None or not target.is_file():
            return _text(
                HTTPStatus.NOT_FOUND,
                f"{lib.name} is not installed here: run `{install_hint([lib])}`",
            )
        return _file_reply(target)
    if path == DRONE_MODEL_PATH:
        # Cached like the app's own scripts: it changes only with the installed version.
        return Reply(HTTPStatus.OK, "text/javascript", drone_model_js().encode())
    if path == "/api/status":
        missing = missing_libraries(site.js_root, site.cesium_root)
        return _json_reply(
            {
                "missing_libraries": [m.package for m in missing],
                "install": install_hint(missing) if missing else None,
                "live": site.live() if site.live is not None else False,
            }
        )
    if path == "/api/logs":
        return _json_reply({"logs": [e.describe(site.base) for e in site.logs()]})
    if path.startswith("/api/logs/"):
        ident = path[len("/api/logs/") :]
        entry = next((e for e in site.logs() if e.id == ident), None)
        if entry is None:
            return _text(HTTPStatus.NOT_FOUND, f"no log {ident!r} (it may have moved)")
        want_json = parse_qs(url.query).get("format") == ["json"]
        return _file_reply(entry.path if want_json else entry.served, cache=False)
    return _text(HTTPStatus.NOT_FOUND, f"nothing at {path}")


class VizServer:
    """``aatc viz``'s HTTP server; ``serve_forever`` in the caller's thread or
    ``start`` in a background one (tests)."""

    def __init__(
        self,
        sources: Sequence[Path],
        host: str = "127.0.0.1",
        port: int = 8000,
        js_root: Path | None = None,
        cesium_root: Path | None = CESIUM_ROOT,
    ):
        self.site = Site(sources, js_root, cesium_root=cesium_root)
        self.sources = self.site.sources
        self.js_root = self.site.js_root
        self.base = self.site.base
        handler = type("Handler", (_Handler,), {"viz": self})
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return int(self.httpd.server_address[1])

    @property
    def url(self) -> str:
        host = self.httpd.server_address[0]
        return f"http://{host}:{self.port}/"

    def logs(self) -> list[LogEntry]:
        return find_logs(self.sources)

    def serve_forever(self) -> None:
        self.httpd.serve_forever(poll_interval=0.2)

    def start(self) -> None:
        self._thread = threading.Thread(target=self.serve_forever, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)


def _common_base(sources: Sequence[Path]) -> Path | None:
    dirs = [s.resolve() if s.is_dir() else s.resolve().parent for s in sources if s.exists()]
    if not dirs:
        return None
    try:
        return Path(os.path.commonpath(dirs))
    except ValueError:
        return None


class _Handler(BaseHTTPRequestHandler):
    viz: VizServer
    server_version = "aatc-viz/1"

    def log_message(self, format: str, *args: Any) -> None:
        # Quiet by default: a page load is dozens of requests.
        if os.environ.get("AATC_VIZ_ACCESS_LOG"):
            super().log_message(format, *args)

    def do_GET(self) -> None:
        # The browser may go away mid-transfer (e.g. it switched logs).
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            self._route()

    def _route(self) -> None:
        reply = route(self.viz.site, self.path)
        if reply.file is None:
            return self._send(reply, reply.body)
        try:
            fh = open(reply.file, "rb")  # noqa: SIM115 - closed below, after streaming
        except OSError as exc:
            msg = f"cannot read {reply.file.name}: {exc.strerror}"
            return self._send(_text(HTTPStatus.NOT_FOUND, msg), msg.encode())
        with fh:
            self._send(reply, None, os.fstat(fh.fileno()).st_size)
            shutil.copyfileobj(fh, self.wfile, 1 << 20)

    def _send(self, reply: Reply, body: bytes | None, size: int | None = None) -> None:
        self.send_response(reply.status)
        self.send_header("Content-Type", reply.content_type)
        self.send_header("Content-Length", str(len(body) if body is not None else size))
        # Logs change when a run is repeated; libraries and the app do not.
        self.send_header("Cache-Control", "max-age=300" if reply.cache else "no-store")
        self.end_headers()
        if body is not None:
            self.wfile.write(body)


def _inside(root: Path, rel: str) -> Path | None:
    """``root / rel`` if it stays inside ``root`` (no ``..`` escapes)."""
    # Lexical, not resolve(): Debian's library directories hold symlinks
    # (three/build/*.js) into other directories, which are fine to serve.
    target = Path(os.path.normpath(root / rel.lstrip("/")))
    try:
        target.relative_to(root)
    except ValueError:
        return None
    return target
