"""``glvol gallery serve DIR``: the gallery page, plus rendering on demand (thesis 8.2).

A :class:`http.server.ThreadingHTTPServer` on the loopback interface by default. It serves the
files of a gallery folder (``glvol gallery ... -o DIR``) and a small JSON API:

``GET /api/status``
    ``{"entries": n, "waiting": k}``.
``POST /api/render``
    A :class:`~glvol.gallery.model.View` as JSON (``entries``, optional ``opacity``, ``color``
    ``"#rrggbb"``, ``azimuth``, ``elevation``, ``size``, ``step_factor``): the union of the
    entries' TFs per volume, adjusted, rendered. Answers ``{"image": "data:image/png;base64,...",
    "scene": TOML text, "ms": render time, "log": [...]}``; the scene file renders to the same
    image with ``glvol render``.
``POST /api/scene``
    The same body: the scene file alone, as a download (``text/plain``, attachment).

Every render runs on one :class:`~glvol.gallery.render.RenderWorker` thread, the server's one
GL context, from a bounded queue. A bad request gets a 4xx JSON ``{"error": "..."}`` that says
what was wrong (400 bad JSON or values, 404 unknown path, 405 method, 411/413 body size, 503
queue full); an error inside a render is a 500 with its message. No request stops the server.
"""
from __future__ import annotations

import base64
import ipaddress
import json
import mimetypes
import sys
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote

from ..errors import GlvolError, SceneError, ValidationError
from .model import Entry, View, combined_layers, scene_text, view_camera
from .render import Busy, RenderWorker, render_layers

#: Largest request body accepted, bytes.
MAX_BODY = 65536
#: Seconds a request waits for its render.
RENDER_TIMEOUT = 300.0


class GalleryState:
    """The gallery folder's data, its volumes (loaded once) and the render worker."""

    def __init__(self, directory, backend: str = None):
        from ..io import load_volume
        from .build import FORMAT, load_source

        self.directory = Path(directory).resolve()
        meta = self.directory / "gallery.json"
        if not meta.is_file():
            raise GlvolError(f"gallery serve: {self.directory} has no gallery.json; build one with "
                             "glvol gallery DATA... -o DIR")
        try:
            self.data = json.loads(meta.read_text())
        except (OSError, ValueError) as exc:
            raise GlvolError(f"gallery serve: cannot read {meta}: {exc}") from None
        if self.data.get("format") != FORMAT:
            raise GlvolError(f"gallery serve: {meta} is not a {FORMAT} file (format {self.data.get('format')!r})")
        self.entries = {d["id"]: Entry.from_json(d) for d in self.data["entries"]}
        self.tables, self.volumes = {}, {}
        for s in self.data["sources"]:
            table = s["table"]
            _, volume = load_source(table["dataset"] if "dataset" in table else table["path"])
            self.tables[s["name"]], self.volumes[s["name"]] = table, volume
        for name, rel in self.data.get("derived", {}).items():
            path = self.directory / rel
            self.tables[name] = {"path": str(path)}
            self.volumes[name] = load_volume(path)
        self.bounds = self.data["bounds"]
        self.worker = RenderWorker(backend)

    def render(self, view: View) -> dict:
        layers = combined_layers(self.entries, view)  # 400 on unknown ids, before queueing
        camera = view_camera(self.bounds, view)
        text = scene_text(layers, self.tables, camera, view.step_factor,
                          "combination of " + ", ".join(view.entries))

        def job(glctx):
            t0 = time.perf_counter()
            image, log = render_layers(layers, self.volumes, camera, view.step_factor, glctx=glctx)
            return image, log, (time.perf_counter() - t0) * 1e3

        image, log, ms = self.worker.submit(job).result(timeout=RENDER_TIMEOUT)
        return {"image": "data:image/png;base64," + base64.b64encode(_png(image)).decode(), "scene": text,
                "ms": round(ms, 1), "log": log}

    def scene(self, view: View) -> str:
        layers = combined_layers(self.entries, view)
        return scene_text(layers, self.tables, view_camera(self.bounds, view), view.step_factor,
                          "combination of " + ", ".join(view.entries))


def _png(image) -> bytes:
    """PNG bytes of a premultiplied RGBA frame over black, as :func:`glvol.write_image` writes it."""
    from ..imageio import write_image

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "frame.png"
        write_image(path, image)
        return path.read_bytes()


class _Handler(BaseHTTPRequestHandler):
    server_version = "glvol-gallery/1"
    state: GalleryState = None
    quiet = False

    def log_message(self, fmt, *args):
        if not self.quiet:
            sys.stderr.write(f"glvol gallery: {self.address_string()} {fmt % args}\n")

    # -- answers ---------------------------------------------------------
    def _send(self, status: int, body: bytes, content_type: str, extra: dict = None):
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj):
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _error(self, status: int, message: str):
        self._json(status, {"error": message, "status": status})

    # -- methods ---------------------------------------------------------
    def do_GET(self):
        self._guard(self._get)

    def do_HEAD(self):
        self._guard(self._get)

    def do_POST(self):
        self._guard(self._post)

    def do_PUT(self):
        self._error(405, f"method PUT not allowed on {self.path}; use GET or POST")

    do_DELETE = do_PATCH = do_PUT

    def _guard(self, fn):
        """Run ``fn``; whatever it raises is answered, never propagated into the server."""
        try:
            fn()
        except (ValidationError, SceneError) as exc:  # the request's values
            self._error(400, str(exc))
        except Busy as exc:
            self._error(503, str(exc))
        except GlvolError as exc:  # the renderer refused or failed (a device limit, a shader): not the request's fault
            self._error(500, str(exc))
        except TimeoutError:
            self._error(504, f"the render took longer than {RENDER_TIMEOUT:g} s")
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as exc:  # a bug or a driver error: reported to the client and on stderr
            sys.stderr.write(f"glvol gallery: error in {self.command} {self.path}: {type(exc).__name__}: {exc}\n")
            try:
                self._error(500, f"{type(exc).__name__}: {exc}")
            except OSError:
                pass

    def _get(self):
        path = unquote(self.path.split("?", 1)[0])
        if path == "/mode.js":
            return self._send(200, b"window.GLVOL_SERVER = true;\n", "text/javascript")
        if path == "/api/status":
            return self._json(200, {"entries": len(self.state.entries), "waiting": self.state.worker.waiting})
        if path.startswith("/api/"):
            return self._error(405 if path in ("/api/render", "/api/scene") else 404,
                               f"{path}: use POST with a JSON body" if path in ("/api/render", "/api/scene")
                               else f"no API endpoint {path}; endpoints: /api/status, /api/render, /api/scene")
        rel = "index.html" if path in ("", "/") else path.lstrip("/")
        root = self.state.directory
        target = (root / rel).resolve()
        if root not in target.parents and target != root or not target.is_file():
            return self._error(404, f"no file {path} in the gallery")
        kind = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        if target.suffix == ".js":
            kind = "text/javascript"
        self._send(200, target.read_bytes(), kind)

    def _body(self):
        length = self.headers.get("Content-Length")
        if length is None:
            self._error(411, "a JSON body with a Content-Length header is required")
            return None
        try:
            n = int(length)
        except ValueError:
            raise ValidationError(f"Content-Length must be a number, got {length!r}") from None
        if n < 0 or n > MAX_BODY:
            self._error(413, f"request body of {n} bytes; at most {MAX_BODY}")
            return None
        raw = self.rfile.read(n)
        try:
            return json.loads(raw.decode("utf-8") or "null")
        except UnicodeDecodeError:
            raise ValidationError("the request body is not UTF-8 text") from None
        except json.JSONDecodeError as exc:
            raise ValidationError(f"the request body is not JSON: {exc}") from None

    def _post(self):
        path = self.path.split("?", 1)[0]
        if path not in ("/api/render", "/api/scene"):
            return self._error(404 if path.startswith("/api/") else 405,
                               f"POST {path}: endpoints are /api/render and /api/scene")
        body = self._body()
        if body is None:
            return
        view = View.from_request(body)
        if path == "/api/scene":
            return self._send(200, self.state.scene(view).encode(), "text/plain; charset=utf-8",
                              {"Content-Disposition": 'attachment; filename="gallery_scene.toml"'})
        self._json(200, self.state.render(view))


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class GalleryServer:
    """The gallery server: ``start()`` serves on a background thread (tests), ``serve_forever()`` in front."""

    def __init__(self, directory, host: str = "127.0.0.1", port: int = 8000, backend: str = None,
                 quiet: bool = False):
        self.state = GalleryState(directory, backend)
        handler = type("GalleryHandler", (_Handler,), {"state": self.state, "quiet": quiet})
        try:
            self.httpd = ThreadingHTTPServer((host, port), handler)
        except OSError as exc:
            self.state.worker.close()
            raise GlvolError(f"gallery serve: cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        self.httpd.daemon_threads = True
        self._thread = None

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host if ':' not in host else f'[{host}]'}:{port}/"

    def start(self) -> "GalleryServer":
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="glvol-gallery-http", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self):
        self.httpd.serve_forever()

    def close(self):
        self.httpd.shutdown() if self._thread else None
        self.httpd.server_close()
        self.state.worker.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
