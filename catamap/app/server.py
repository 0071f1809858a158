"""The HTTP side of the interactive calibration tool (standard library only).

One :class:`ThreadingHTTPServer`; the page (``static/index.html``) holds the
calibration document and the undo history, and sends the whole document with
every request, so two tabs never share hidden server state.

Routes (JSON in and out unless said otherwise; errors are
``{"error": message}`` with status 400, 403, 404 or 413)::

    GET  /                      the page;  GET /static/<name>: its assets
    GET  /files/<path>          a file of the working folder (read only)
    GET  /api/state             start calibration, parameter specs, image,
                                modules (all available), working-folder files
    POST /api/params            {calib} -> slider specs for that document
    POST /api/update            {calib, image, options} -> binary: "CMAP",
                                uint32 header length, JSON header, then the
                                blocks it lists (bird's-eye RGBA, overlay
                                curves; see Engine.update)
    POST /api/map               {calib} -> the same binary layout: x_mm, y_mm
                                float32 and status uint8 of every pixel
                                centre (see Engine.ground_map)
    POST /api/trace             {calib, points: [[u, v], ...]} -> the same
                                objects as ``catamap trace CALIB U V --json``
    POST /api/project           {calib, points: [[x, y], ...]}
    GET  /api/image?id=         the image as PNG
    POST /api/upload?name=      raw image bytes (limit 20 MB) -> image info
    POST /api/features          {calib, image} -> features and mask PNG
    POST /api/job               {kind: autocal | selfcal, calib, image, field}
    GET  /api/job?id=           progress and, when done, the calibration
    POST /api/parse             {text, name} -> validated document
    POST /api/open              {name} -> document of a working-folder file
    POST /api/save              {name, calib} -> written atomically, the old
                                version kept as name~
    POST /api/yaml              {calib} -> the YAML text (download)
    POST /api/export            {calib, format: npz | bin, image?, mask?,
                                save_as?} -> the map file (download)

Only 127.0.0.1 is bound unless the caller passes another host.
"""

from __future__ import annotations

import base64
import json
import mimetypes
import os
import secrets
import socket
import struct
import sys
import tempfile
import threading
import traceback
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import cv2
import numpy as np

from catamap.app import guard
from catamap.app import params as params_mod
from catamap.app.engine import MAX_UPLOAD_BYTES, Engine, decode_image
from catamap.maps.distance_map import compute_map
from catamap.maps.export import write_lut
from catamap.model import calibration as calib_mod
from catamap.synth.field import BUILTIN_FIELDS
from catamap.util.fileio import InputError, write_bytes_atomic, write_text_atomic
from catamap.util.imagehead import image_size

STATIC_DIR = Path(__file__).resolve().parent / "static"
MAX_JSON_BYTES = 4 * 1024 * 1024
CALIB_SUFFIXES = (".yaml", ".yml")
# the page's modules, all part of catamap (/api/state still lists them)
MODULES = ("views", "features", "autocal", "selfcal", "render", "field")


class RequestError(Exception):
    """A request the tool refuses; ``status`` is the HTTP status."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def safe_path(workdir: Path, name: str, must_exist: bool = True) -> Path:
    """The file ``name`` inside ``workdir``, or RequestError(403).

    Refuses absolute paths, ``..`` components, NUL bytes and anything whose
    real path (symlinks resolved) leaves the working folder."""
    if not isinstance(name, str) or not name or "\x00" in name:
        raise RequestError(403, f"{name!r}: not a file name in the working folder")
    parts = Path(name.replace("\\", "/")).parts
    if Path(name).is_absolute() or name.startswith(("/", "\\")) or ".." in parts or (parts and ":" in parts[0]):
        raise RequestError(403, f"{name}: refused: only files inside the working folder {workdir} are served")
    root = workdir.resolve()
    real = (root / name).resolve()
    if real != root and root not in real.parents:
        raise RequestError(403, f"{name}: refused: it leads outside the working folder {workdir}")
    if must_exist and not real.is_file():
        raise RequestError(404, f"{name}: no such file in the working folder {workdir}")
    return real


def workdir_files(workdir: Path, limit: int = 200) -> dict:
    """Calibration files (*.yaml, *.yml) and images in the working folder
    (top level and one level down), relative names."""
    root = workdir.resolve()
    calibs, images = [], []
    for pattern in ("*", "*/*"):
        for p in sorted(root.glob(pattern)):
            if not p.is_file() or p.name.startswith("."):
                continue
            try:
                p.resolve().relative_to(root)
            except ValueError:  # a symlink out of the folder
                continue
            rel = p.relative_to(root).as_posix()
            if p.suffix.lower() in CALIB_SUFFIXES:
                calibs.append(rel)
            elif p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp"):
                images.append(rel)
    return {"calibrations": calibs[:limit], "images": images[:limit]}


class App:
    """The tool's state: the engine, the working folder and the save lock."""

    def __init__(self, calib: calib_mod.Calibration, image: np.ndarray | None = None, image_name: str = "image",
                 workdir: str | Path = "."):
        self.workdir = Path(workdir).resolve()
        if not self.workdir.is_dir():
            raise InputError(f"{workdir}: the working folder does not exist")
        self.calib = calib
        self.engine = Engine(calib, image, image_name)
        self.save_lock = threading.Lock()
        # the per-session token the page sends with every POST (X-Catamap-Token)
        self.token = secrets.token_urlsafe(24)

    def state(self) -> dict:
        """The answer of GET /api/state (see the module docstring)."""
        doc = self.calib.to_dict()
        mods = {k: {"available": True, "reason": ""} for k in MODULES}
        fields = list(BUILTIN_FIELDS)
        return {"calib": doc, "calib_source": self.calib.source, "params": params_mod.parameter_specs(doc),
                "image": self.engine.image_info(self.engine.start_image_id), "modules": mods,
                "fields": fields, "scene_pose": self.engine.scene_pose, "notes": self.engine.notes,
                "workdir": str(self.workdir), "files": workdir_files(self.workdir),
                "max_upload_bytes": MAX_UPLOAD_BYTES, "token": self.token}

    def save(self, name: str, doc: dict) -> dict:
        """Validate and write a calibration into the working folder: atomic
        rename, the previous version kept as ``name~``; concurrent saves are
        serialised (last write wins)."""
        if not isinstance(name, str) or not name.lower().endswith(CALIB_SUFFIXES):
            raise RequestError(400, f"{name!r}: a calibration is saved as a .yaml or .yml file")
        path = safe_path(self.workdir, name, must_exist=False)
        calib = calib_mod.from_dict(doc, name)
        with self.save_lock:
            existed = path.exists()
            write_text_atomic(path, calib.to_yaml(), backup=True)
        return {"saved": path.relative_to(self.workdir).as_posix(),
                "backup": (path.name + "~") if existed else None}

    def open(self, name: str) -> dict:
        """The document, name and parameter specs of a calibration in the working folder."""
        path = safe_path(self.workdir, name)
        calib = calib_mod.load(path)
        doc = calib.to_dict()
        return {"calib": doc, "name": path.relative_to(self.workdir).as_posix(),
                "params": params_mod.parameter_specs(doc)}

    def export(self, req: dict) -> tuple[bytes, str, str]:
        """The distance map of the page's calibration as .npz or the binary
        LUT (catamap.maps.export.write_lut); optionally also saved in the folder.

        Returns
        -------
        (file bytes, content type, download name)
        """
        fmt = req.get("format", "npz")
        if fmt not in ("npz", "bin"):
            raise RequestError(400, f"format: expected npz or bin, got {fmt!r}")
        calib = calib_mod.from_dict(req.get("calib"), "<page>")
        mask = None
        if req.get("mask") and req.get("image"):
            feats = self.engine.features(req["image"], req["calib"])
            mask = _mask_from_png(feats["mask_png_base64"], calib.image_size)
        with self.engine.compute_lock:
            dmap = compute_map(calib, mask=mask)
        with tempfile.TemporaryDirectory(prefix="catamap-export-") as d:
            tmp = Path(d) / f"map.{fmt}"
            if fmt == "npz":
                dmap.save(tmp)
            else:
                write_lut(tmp, dmap)
            data = tmp.read_bytes()
        name = req.get("save_as")
        if name:
            if not str(name).endswith("." + fmt):
                raise RequestError(400, f"{name}: expected a .{fmt} file name")
            path = safe_path(self.workdir, name, must_exist=False)
            write_bytes_atomic(path, data, backup=True)
        ctype = "application/octet-stream"
        return data, ctype, f"catamap-map.{fmt}"


def _mask_from_png(b64: str, size: tuple[int, int]):
    """The usable mask (1 usable) back from the page's red mask PNG of ``size`` (W, H)."""
    data = base64.b64decode(b64)
    if image_size(data) != tuple(size):
        raise RequestError(400, f"mask: expected a {size[0]} x {size[1]} PNG")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 3 or img.shape[2] != 4:
        raise RequestError(400, "mask: expected an RGBA PNG")
    return (img[..., 3] == 0).astype(np.uint8)


def pack_update(header: dict, blocks: list[tuple[str, bytes]]) -> bytes:
    """The binary answer of /api/update (see the module docstring)."""
    offset = 0
    index = []
    for name, data in blocks:
        index.append({"name": name, "offset": offset, "bytes": len(data)})
        offset += (len(data) + 3) // 4 * 4
    head = dict(header, blocks=index)
    hj = json.dumps(head, allow_nan=False, default=float).encode("utf-8")
    hj += b" " * ((-len(hj)) % 4)
    parts = [b"CMAP", struct.pack("<I", len(hj)), hj]
    for _, data in blocks:
        parts += [data, b"\0" * ((-len(data)) % 4)]
    return b"".join(parts)


# (method, path) -> handler method; a path ending in "/" (other than "/") is a
# folder: its handler gets the rest of the path.  HEAD is served as GET.
ROUTES = {
    ("GET", "/"): "get_index",
    ("GET", "/index.html"): "get_index",
    ("GET", "/static/"): "get_static",
    ("GET", "/files/"): "get_file",
    ("GET", "/api/state"): "get_state",
    ("GET", "/api/image"): "get_image",
    ("GET", "/api/job"): "get_job",
    ("GET", "/favicon.ico"): "get_favicon",
    ("POST", "/api/update"): "post_update",
    ("POST", "/api/trace"): "post_trace",
    ("POST", "/api/map"): "post_map",
    ("POST", "/api/project"): "post_project",
    ("POST", "/api/upload"): "post_upload",
    ("POST", "/api/features"): "post_features",
    ("POST", "/api/job"): "post_job",
    ("POST", "/api/parse"): "post_parse",
    ("POST", "/api/open"): "post_open",
    ("POST", "/api/save"): "post_save",
    ("POST", "/api/yaml"): "post_yaml",
    ("POST", "/api/export"): "post_export",
    ("POST", "/api/params"): "post_params",
}


def route(method: str, path: str) -> tuple[str, str] | None:
    """The handler method name and its argument (the path, or the rest of it
    under a folder route) for a request; None if no route matches."""
    for (m, prefix), name in ROUTES.items():
        folder = prefix != "/" and prefix.endswith("/")
        if m == method and (path == prefix or (folder and path.startswith(prefix))):
            return name, (path[len(prefix):] if folder else path)
    return None


class AppServer(ThreadingHTTPServer):
    """A threading HTTP server that serves one :class:`App` (``self.app``)."""

    daemon_threads = True
    # Why: 50 parallel requests were reset with the default backlog of 5
    request_queue_size = 128

    def __init__(self, address: tuple[str, int], app: App):
        self.app = app
        super().__init__(address, Handler)
        self.allowed_hosts = guard.allowed_hosts(address[0], self.server_address[1], socket.gethostname())

    def handle_error(self, request, client_address) -> None:
        """A client that went away is not an error worth a traceback."""
        if isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
            return
        super().handle_error(request, client_address)


class Handler(BaseHTTPRequestHandler):
    """One request of the tool: :data:`ROUTES` picks the method; a
    :class:`RequestError` or an invalid input becomes a JSON error answer."""

    server_version = "catamap-app"
    protocol_version = "HTTP/1.1"
    timeout = 20  # seconds: an idle or stalled connection does not hold a thread for long
    server: AppServer

    @property
    def app(self) -> App:
        """The tool this request is for."""
        return self.server.app

    def log_message(self, fmt: str, *args) -> None:  # quiet: the terminal shows only the address
        if os.environ.get("CATAMAP_APP_LOG"):
            super().log_message(fmt, *args)

    def do_GET(self) -> None:
        self._dispatch("GET")

    def do_HEAD(self) -> None:
        self._dispatch("GET")

    def do_POST(self) -> None:
        self._dispatch("POST")

    # -- plumbing ---------------------------------------------------------
    def _send(self, status, body: bytes, ctype: str, extra=None):
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        # the page may load nothing from anywhere else (no CDN), nor be framed
        self.send_header("Content-Security-Policy", "default-src 'self'; img-src 'self' data: blob:; "
                                                    "connect-src 'self'; frame-ancestors 'none'")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, obj, status=200):
        self._send(status, json.dumps(obj, allow_nan=False, default=float).encode("utf-8"),
                   "application/json; charset=utf-8")

    def _error(self, status, message):
        self._json({"error": message}, status)

    def _body(self, limit: int) -> bytes:
        if self.headers.get("Transfer-Encoding"):  # chunked bodies are not read: say so, and do not reuse the stream
            self.close_connection = True
            raise RequestError(411, "request body: send it with a Content-Length, not chunked")
        try:
            n = guard.content_length(self.headers.get("Content-Length"), limit)
        except guard.Refused as exc:
            self.close_connection = True  # the body is not read: the connection cannot be reused
            raise RequestError(exc.status, str(exc)) from None
        data = self.rfile.read(n) if n > 0 else b""
        if len(data) != n:
            self.close_connection = True
            raise RequestError(400, f"request body: {len(data)} of the {n} bytes announced arrived")
        return data

    def _json_body(self) -> dict:
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if ctype != "application/json":
            self.close_connection = True
            raise RequestError(415, f"request body: expected Content-Type application/json, got {ctype or 'none'}")
        data = self._body(MAX_JSON_BYTES)
        try:
            obj = json.loads(data.decode("utf-8") or "{}")
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise RequestError(400, f"request body: not valid JSON ({exc})") from None
        except RecursionError:
            raise RequestError(400, "request body: JSON nested too deeply") from None
        if not isinstance(obj, dict):
            raise RequestError(400, "request body: expected a JSON object")
        return obj

    def _dispatch(self, method: str):
        url = urllib.parse.urlsplit(self.path)
        self.query = dict(urllib.parse.parse_qsl(url.query))
        path = urllib.parse.unquote(url.path)
        try:
            guard.check_request(self.headers, method, self.server.allowed_hosts, self.app.token)
            found = route(method, path)
            if found is None:
                raise RequestError(404, f"{path}: no such page")
            name, arg = found
            getattr(self, name)(arg)
        except guard.Refused as exc:
            self.close_connection = True
            self._error(exc.status, str(exc))
        except RequestError as exc:
            self._error(exc.status, str(exc))
        except (MemoryError, RecursionError) as exc:
            self._error(400, f"request refused: past the app's limits ({type(exc).__name__})")
        except (calib_mod.CalibrationError, InputError, ValueError, KeyError, TypeError) as exc:
            self._error(400, str(exc) if not isinstance(exc, KeyError) else f"missing {exc}")
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as exc:  # a bug: tell the page instead of dropping the connection
            self.log_error("internal error on %s: %r", path, exc)
            traceback.print_exc()
            self._error(500, f"internal error: {type(exc).__name__}: {exc}")

    # -- static -----------------------------------------------------------
    def get_index(self, _: str) -> None:
        self._static_file("index.html")

    def get_static(self, name: str) -> None:
        self._static_file(name)

    def get_favicon(self, _: str) -> None:
        self._send(204, b"", "image/x-icon")

    def _static_file(self, name):
        # only the files that ship in static/, by exact name
        allowed = {p.name: p for p in STATIC_DIR.iterdir() if p.is_file()}
        if name not in allowed:
            raise RequestError(404, f"/static/{name}: no such asset")
        ctype = mimetypes.guess_type(name)[0] or "application/octet-stream"
        if ctype.startswith("text/") or ctype.endswith("javascript"):
            ctype += "; charset=utf-8"
        self._send(200, allowed[name].read_bytes(), ctype)

    def get_file(self, rel: str) -> None:
        path = safe_path(self.app.workdir, rel)
        ctype = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
        if not (ctype.startswith("image/") and "svg" not in ctype):
            # a page or script in the folder must not run as part of the tool
            ctype = "text/plain; charset=utf-8" if ctype.startswith("text/") or path.suffix in CALIB_SUFFIXES \
                else "application/octet-stream"
        self._send(200, path.read_bytes(), ctype)

    # -- API --------------------------------------------------------------
    def get_state(self, _: str) -> None:
        self._json(self.app.state())

    def get_image(self, _: str) -> None:
        self._send(200, self.app.engine.image_png(self.query.get("id", "")), "image/png")

    def post_update(self, _: str) -> None:
        req = self._json_body()
        opts = params_mod.check_options(req.get("options") or {}, self._field_name)
        header, blocks = self.app.engine.update(req.get("calib"), req.get("image", ""), opts)
        self._send(200, pack_update(header, blocks), "application/octet-stream")

    def post_map(self, _: str) -> None:
        header, blocks = self.app.engine.ground_map(self._json_body().get("calib"))
        self._send(200, pack_update(header, blocks), "application/octet-stream")

    def post_trace(self, _: str) -> None:
        req = self._json_body()
        self._json({"points": self.app.engine.trace_points(req.get("calib"), req.get("points", []))})

    def post_project(self, _: str) -> None:
        req = self._json_body()
        self._json({"points": self.app.engine.project_points(req.get("calib"), req.get("points", []))})

    def post_upload(self, _: str) -> None:
        name = os.path.basename(self.query.get("name", "upload")) or "upload"
        data = self._body(MAX_UPLOAD_BYTES)
        image = decode_image(data, name)
        iid = self.app.engine.add_image(image, name)
        self._json(self.app.engine.image_info(iid))

    def post_features(self, _: str) -> None:
        req = self._json_body()
        self._json(self.app.engine.features(req.get("image", ""), req.get("calib")))

    def post_job(self, _: str) -> None:
        req = self._json_body()
        field = self._field_name(req["field"]) if req.get("field") else None
        guard.prune_jobs(self.app.engine.jobs)
        job = self.app.engine.start_job(req.get("kind", ""), req.get("calib"), req.get("image", ""), field)
        self._json(job.to_dict())

    def _field_name(self, name: object) -> str:
        """A built-in field name, or a field file inside the working folder (its real path)."""
        if name in BUILTIN_FIELDS:
            return str(name)
        if not isinstance(name, str) or not name.lower().endswith(CALIB_SUFFIXES):
            raise RequestError(403, f"field: expected a built-in field ({', '.join(BUILTIN_FIELDS)}) "
                                    "or a .yaml file inside the working folder")
        return str(safe_path(self.app.workdir, name))

    def get_job(self, _: str) -> None:
        job = self.app.engine.jobs.get(self.query.get("id", ""))
        if job is None:
            raise RequestError(404, f"job {self.query.get('id')!r}: no such job")
        self._json(job.to_dict())

    def post_parse(self, _: str) -> None:
        req = self._json_body()
        name = os.path.basename(str(req.get("name") or "upload.yaml"))
        calib = calib_mod.loads(str(req.get("text", "")), name)
        doc = calib.to_dict()
        self._json({"calib": doc, "name": name, "params": params_mod.parameter_specs(doc)})

    def post_params(self, _: str) -> None:
        req = self._json_body()
        doc = calib_mod.from_dict(req.get("calib"), "<page>").to_dict()
        self._json({"params": params_mod.parameter_specs(doc)})

    def post_open(self, _: str) -> None:
        self._json(self.app.open(self._json_body().get("name")))

    def post_save(self, _: str) -> None:
        req = self._json_body()
        res = self.app.save(req.get("name"), req.get("calib"))
        res["files"] = workdir_files(self.app.workdir)
        self._json(res)

    def post_yaml(self, _: str) -> None:
        calib = calib_mod.from_dict(self._json_body().get("calib"), "<page>")
        self._send(200, calib.to_yaml().encode("utf-8"), "application/x-yaml; charset=utf-8",
                   {"Content-Disposition": 'attachment; filename="calibration.yaml"'})

    def post_export(self, _: str) -> None:
        data, ctype, fname = self.app.export(self._json_body())
        self._send(200, data, ctype, {"Content-Disposition": f'attachment; filename="{fname}"'})


def make_server(app: App, host: str = "127.0.0.1", port: int = 8765) -> AppServer:
    """A server bound to (host, port); port 0 picks a free port.

    Parameters
    ----------
    app : App
    host : str
    port : int

    Returns
    -------
    AppServer (not yet serving: call ``serve_forever``)
    """
    server = AppServer((host, port), app)
    threading.Thread(target=app.engine.warm_up, name="catamap-warm-up", daemon=True).start()
    return server


def address(server: ThreadingHTTPServer) -> str:
    """The server's URL, ``http://host:port/``."""
    host, port = server.server_address[:2]
    return f"http://{host}:{port}/"


def start_in_thread(app: App, host: str = "127.0.0.1", port: int = 0) -> AppServer:
    """Serve ``app`` from a daemon thread (tests, screenshots).  Returns the
    server; ``server.shutdown(); server.server_close()`` stops it."""
    server = make_server(app, host, port)
    threading.Thread(target=server.serve_forever, name="catamap-app", daemon=True).start()
    return server
