"""What the interactive tool computes, independent of HTTP.

:class:`Engine` holds the images (by id) and caches the views of recent
calibrations.  Every number it gives comes from the one tracer
(:mod:`catamap.model.trace`) and the views package; nothing here traces rays.
"""

from __future__ import annotations

import base64
import hashlib
import inspect
import json
import math
import os
import tempfile
import threading
import time
import uuid
from collections import OrderedDict

import cv2
import numpy as np
from numpy.typing import ArrayLike

from catamap import views
from catamap.calibrate import pipeline
from catamap.detect.features import find_features
from catamap.detect.mask import mask_from_features
from catamap.maps import analysis
from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.synth import field as field_mod
from catamap.synth.render import render
from catamap.synth.scene import load_scene
from catamap.util.cache import LRUCache
from catamap.util.fileio import InputError, read_image
from catamap.util.fit2d import fit_circle

MAX_UPLOAD_BYTES = 20 * 1024 * 1024
# magic numbers of the image formats accepted (others are refused before
# any decoder sees them)
IMAGE_MAGIC = {b"\x89PNG\r\n\x1a\n": "png", b"\xff\xd8\xff": "jpg", b"BM": "bmp",
               b"II*\x00": "tif", b"MM\x00*": "tif", b"P5": "pgm", b"P6": "ppm"}


def decode_image(data: bytes, filename: str) -> np.ndarray:
    """Uploaded bytes -> RGB uint8 (H, W, 3), through catamap.util.fileio.read_image
    (the same checks as the command line).

    Parameters
    ----------
    data : bytes
        The uploaded file.
    filename : str
        The name errors give.

    Returns
    -------
    (H, W, 3) uint8 RGB

    Raises
    ------
    InputError
        Empty, over the upload limit, not an image format, or undecodable.
    """
    if not data:
        raise InputError(f"{filename}: empty file, expected an image (PNG, JPEG or BMP)")
    if len(data) > MAX_UPLOAD_BYTES:
        raise InputError(f"{filename}: {len(data)} bytes is over the upload limit of {MAX_UPLOAD_BYTES} bytes")
    kind = next((k for m, k in IMAGE_MAGIC.items() if data.startswith(m)), None)
    if kind is None:
        raise InputError(f"{filename}: not an image (expected a PNG, JPEG, BMP, TIFF or PNM file)")
    with tempfile.TemporaryDirectory(prefix="catamap-upload-") as d:
        tmp = os.path.join(d, "upload." + kind)
        with open(tmp, "wb") as fh:
            fh.write(data)
        try:
            return read_image(tmp)
        except InputError as exc:
            raise InputError(str(exc).replace(tmp, filename)) from None


def encode_png(image: np.ndarray) -> bytes:
    """An RGB (H, W, 3), RGBA (H, W, 4) or grey (H, W) uint8 image as PNG bytes."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_RGBA2BGRA)
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise InputError("could not encode PNG")
    return buf.tobytes()


def calib_from_doc(doc: dict, source: str = "<page>") -> calib_mod.Calibration:
    """Validate a calibration document sent by the page (CalibrationError if invalid)."""
    return calib_mod.from_dict(doc, source)


class _Curves:
    """Polylines packed into one float32 block: (u, v) pairs, NaN at breaks.
    :meth:`add` returns ``[first point, number of points]`` for the header."""

    def __init__(self):
        self.parts = []
        self.n = 0

    def add(self, u, v) -> list:
        uv = np.stack([np.asarray(u, np.float64).ravel(), np.asarray(v, np.float64).ravel()], axis=1)
        # off-frame points may lie far out: the page clips at the canvas anyway
        uv[~np.all(np.isfinite(uv) & (np.abs(uv) < 1e5), axis=1)] = np.nan
        self.parts.append(uv.astype(np.float32))
        ref = [self.n, int(uv.shape[0])]
        self.n += uv.shape[0]
        return ref

    def data(self) -> bytes:
        return np.concatenate(self.parts).tobytes() if self.parts else b""


def rim_and_lens_in_image(calib: calib_mod.Calibration, n: int = 180) -> tuple[np.ndarray, np.ndarray]:
    """The mirror rim (analysis.rim_in_image) and where the camera sees its
    own lens (analysis.lens_centre_in_image) in the image.

    Returns
    -------
    rim : (n, 2) float64, pixels (u, v)
    lens : (2,) float64, the lens-centre pixel
    """
    rim = analysis.rim_in_image(calib, n)
    return np.c_[rim["u"], rim["v"]], np.array(analysis.lens_centre_in_image(calib))


class Job:
    """A long computation (automatic mode, field fit) run in a thread, with
    progress the page polls."""

    def __init__(self, kind: str):
        self.id = uuid.uuid4().hex[:12]
        self.kind = kind
        self.state = "running"
        self.progress = 0.0
        self.message = "starting"
        self.result = None
        self.error = None
        self.started = time.time()
        self.finished = None

    def report(self, *args) -> None:
        """Progress callback: accepts ``(step_name, fraction)`` (catamap.autocal)
        or ``(fraction, message)``, or either alone."""
        for a in args:
            if isinstance(a, (int, float)) and not isinstance(a, bool):
                self.progress = float(min(max(a, 0.0), 1.0))
            elif a is not None:
                self.message = str(a)

    def to_dict(self) -> dict:
        end = self.finished or time.time()
        return {"id": self.id, "kind": self.kind, "state": self.state, "progress": self.progress,
                "message": self.message, "error": self.error, "result": self.result,
                "elapsed_s": round(end - self.started, 3)}


def _call_with_progress(fn, job: Job, *args, **kwargs):
    """Call ``fn``, passing a progress callback if it takes one."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        params = {}
    for name in ("progress", "on_progress", "callback"):
        if name in params:
            kwargs[name] = job.report
            break
    return fn(*args, **kwargs)


class Engine:
    """Images, views and jobs of one running tool.

    Parameters
    ----------
    calib : Calibration
        The calibration the page starts with.
    image : (H, W, 3) uint8 or None
        The starting image; None renders the reference scene
        (:func:`catamap.synth.render.render`).
    image_name : str
    """

    def __init__(self, calib: calib_mod.Calibration, image: np.ndarray | None = None, image_name: str = "image"):
        self.start_calib = calib
        self.images: OrderedDict[str, dict] = OrderedDict()
        self.images_lock = threading.Lock()
        self.views = LRUCache(6)
        self.features_cache = LRUCache(8)
        self.maps = LRUCache(4)
        self._fields = LRUCache(16)
        # one computation at a time: the two cores are busy with one anyway,
        # and the caches of the modules underneath are not made for threads
        self.compute_lock = threading.RLock()
        self.jobs: dict[str, Job] = {}
        self.notes: list[str] = []
        self.scene_pose = None
        if image is None:
            image, image_name = self._start_image(calib)
        self.start_image_id = self.add_image(image, image_name)

    def warm_up(self) -> None:
        """Run the draft and full view paths once for a nearby calibration,
        so that the first slider move does not pay for compiling or loading
        the compiled kernels (seconds).  Call from a background thread."""
        try:
            doc = self.start_calib.to_dict()
            doc["ground"]["mirror_height_mm"] += 0.5
            for draft in (True, False):
                with self.compute_lock:
                    self._compute(calib_from_doc(doc), self.start_image_id, {"draft": draft})
        except Exception:  # only a warm-up: a real request will report the problem
            pass

    # -- images ------------------------------------------------------------
    def _start_image(self, calib):
        scene = load_scene("reference")
        image, _ = render(calib, scene)
        # the field lines' pose, for the overlay
        self.scene_pose = {"field": scene.field, **scene.pose}
        return np.asarray(image, dtype=np.uint8), "rendered reference robot"

    def add_image(self, image: np.ndarray, name: str) -> str:
        """Keep an image (the last 8); returns its id (a hash of its pixels)."""
        img = np.ascontiguousarray(image[..., :3] if image.ndim == 3 else np.stack([image] * 3, -1))
        iid = hashlib.sha1(img.tobytes() + str(img.shape).encode()).hexdigest()[:16]
        with self.images_lock:
            if iid not in self.images:
                self.images[iid] = {"image": img, "name": name, "png": None}
                while len(self.images) > 8:
                    self.images.popitem(last=False)
            self.images.move_to_end(iid)
        return iid

    def image(self, iid: str) -> dict:
        """The entry of an image id: ``image`` (H, W, 3) uint8, ``name``, ``png``."""
        with self.images_lock:
            entry = self.images.get(iid)
        if entry is None:
            raise InputError(f"image {iid!r}: not known to the server (it was replaced; open it again)")
        return entry

    def image_png(self, iid: str) -> bytes:
        """The image as PNG bytes (encoded once)."""
        entry = self.image(iid)
        if entry["png"] is None:
            entry["png"] = encode_png(entry["image"])
        return entry["png"]

    def image_info(self, iid: str) -> dict:
        """``{"id", "name", "width", "height"}`` of an image."""
        e = self.image(iid)
        H, W = e["image"].shape[:2]
        return {"id": iid, "name": e["name"], "width": W, "height": H}

    # -- the live views ----------------------------------------------------
    def update(self, doc: dict, iid: str, opts: dict) -> tuple[dict, list[tuple[str, bytes]]]:
        """Everything the page redraws after a parameter change.

        Returns the JSON header (overlays, sizes, timings) and the binary
        blocks: ``birdseye`` (N x N x 4 RGBA uint8) and ``curves`` (float32
        (u, v) pairs of every overlay polyline, NaN at breaks; the header
        gives each overlay's [first point, count]).  ``opts``: mm_per_px,
        extent_mm, draft, grid_spacing_mm, grid_circles_mm, grid_step_mm,
        field, pose_x_mm, pose_y_mm, pose_heading_deg.
        """
        calib = calib_from_doc(doc)
        opts = dict(opts or {})
        key = json.dumps([calib.to_yaml(), iid, opts], sort_keys=True)
        cached = key in self.views
        with self.compute_lock:
            header, blocks = self.views.get_or(key, lambda: self._compute(calib, iid, opts))
        return dict(header, cached=cached), blocks

    def _compute(self, calib, iid, opts):
        t0 = time.perf_counter()
        timings = {}
        W, H = calib.image_size
        notes = []
        draft = bool(opts.get("draft", False))
        image = self.image(iid)["image"]
        if image.shape[:2] != (H, W):
            notes.append(f"the image is {image.shape[1]} x {image.shape[0]} px but camera.image_size_px is "
                         f"[{W}, {H}]: the views use a blank frame")
            image = np.full((H, W, 3), 64, np.uint8)
        blocks = []
        header = {"width": W, "height": H, "notes": notes, "draft": draft, "overlays": {}}
        curves = _Curves()
        t1 = time.perf_counter()
        rim_uv, lens_uv = rim_and_lens_in_image(calib)
        cu, cv, r = fit_circle(rim_uv[:, 0], rim_uv[:, 1])
        header["overlays"]["rim"] = {"center_px": [cu, cv], "radius_px": r,
                                      "curve": curves.add(np.r_[rim_uv[:, 0], rim_uv[:1, 0]],
                                                          np.r_[rim_uv[:, 1], rim_uv[:1, 1]])}
        header["overlays"]["lens"] = {"center_px": [float(lens_uv[0]), float(lens_uv[1])]}
        timings["rim_ms"] = (time.perf_counter() - t1) * 1e3
        self._views(calib, image, opts, draft, header, blocks, curves, timings)
        blocks.append(("curves", curves.data()))
        timings["total_ms"] = (time.perf_counter() - t0) * 1e3
        header["timings"] = {k: round(v, 1) for k, v in timings.items()}
        return header, blocks

    def _views(self, calib, image, opts, draft, header, blocks, curves, timings):
        """The bird's-eye view, the grid and the field overlay of :meth:`_compute`."""
        mm_per_px = float(opts.get("mm_per_px", 10.0))
        extent = float(opts.get("extent_mm", 6000.0))
        header["birdseye"] = {"available": True, "reason": "", "mm_per_px": mm_per_px, "extent_mm": extent}
        # draft (while a slider is dragged): a coarser remap table (nodes every
        # 16 output px instead of 4) and grid curves sampled every 60 mm, not
        # 20; the full views replace them when the slider is released
        step = 60.0 if draft else float(opts.get("grid_step_mm", 20.0))
        t2 = time.perf_counter()
        table = views.birdseye_table(calib, mm_per_px, extent, coarse=16 if draft else 4)
        be = views.birdseye(image, calib, table=table)
        timings["birdseye_ms"] = (time.perf_counter() - t2) * 1e3
        header["birdseye"]["size"] = int(be.shape[0])
        blocks.append(("birdseye", np.ascontiguousarray(be).tobytes()))
        t3 = time.perf_counter()
        spacing = float(opts.get("grid_spacing_mm", 500.0))
        circles = tuple(float(c) for c in opts.get("grid_circles_mm", (1000.0, 2000.0)))
        grid = views.grid_curves(calib, spacing, circles, extent, step_mm=step)
        header["overlays"]["grid"] = [{"kind": c.kind, "value_mm": c.value_mm, "label": c.label,
                                       "label_px": c.label_px, "curve": curves.add(c.u, c.v)}
                                      for c in grid]
        timings["grid_ms"] = (time.perf_counter() - t3) * 1e3
        fld = opts.get("field")
        if fld:
            t4 = time.perf_counter()
            header["overlays"]["field"] = self._field_overlay(calib, fld, opts, extent, step, curves)
            timings["field_ms"] = (time.perf_counter() - t4) * 1e3

    def ground_map(self, doc: dict) -> tuple[dict, list[tuple[str, bytes]]]:
        """The ground point of every pixel centre, for the readout: blocks
        ``x_mm``, ``y_mm`` (H x W float32, NaN where the status is not 0) and
        ``status`` (H x W uint8) -- exactly ``catamap trace`` of the integer
        pixels (catamap.model.trace.ground_from_pixel), rounded to float32.
        Kept out of :meth:`update` so that dragging a slider redraws the views
        without waiting for it."""
        calib = calib_from_doc(doc)

        def make():
            t0 = time.perf_counter()
            W, H = calib.image_size
            U, V = self._pixel_grid(W, H)
            x, y, st = trace.ground_from_pixel(calib, U, V)
            blocks = [("x_mm", x.astype(np.float32).tobytes()), ("y_mm", y.astype(np.float32).tobytes()),
                      ("status", st.astype(np.uint8).tobytes())]
            return {"width": W, "height": H, "timings": {"map_ms": round((time.perf_counter() - t0) * 1e3, 1)}}, blocks

        with self.compute_lock:
            return self.maps.get_or(calib.to_yaml(), make)

    _GRIDS = LRUCache(4)

    @classmethod
    def _pixel_grid(cls, W, H):
        return cls._GRIDS.get_or((W, H), lambda: np.meshgrid(np.arange(W, dtype=np.float64),
                                                             np.arange(H, dtype=np.float64)))

    def _field_overlay(self, calib, name, opts, extent, step, curves):
        fld = self._field(name)
        pose = (float(opts.get("pose_x_mm", 0.0)), float(opts.get("pose_y_mm", 0.0)),
                math.radians(float(opts.get("pose_heading_deg", 0.0))))
        lines = views.grid_curves(calib, None, (), extent, field=fld, pose=pose, step_mm=step)
        # the same centre-lines in the robot frame, for the bird's-eye view
        ground = [curves.add(c[2], c[3]) for c in views.field_curves(fld, pose, step)]
        return {"image": [curves.add(c.u, c.v) for c in lines], "ground": ground}

    def _field(self, name):
        return self._fields.get_or(name, lambda: field_mod.load_field(name))

    # -- pointer queries -----------------------------------------------------
    def trace_points(self, doc: dict, points: ArrayLike) -> list[dict]:
        """``catamap trace CALIB U V --json`` for each (u, v): same keys."""
        calib = calib_from_doc(doc)
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        with self.compute_lock:
            x, y, st = trace.ground_from_pixel(calib, pts[:, 0], pts[:, 1])
        out = []
        for i in range(pts.shape[0]):
            ok = st[i] == trace.VALID
            out.append({"u": float(pts[i, 0]), "v": float(pts[i, 1]),
                        "x_mm": float(x[i]) if ok else None, "y_mm": float(y[i]) if ok else None,
                        "r_mm": float(math.hypot(x[i], y[i])) if ok else None,
                        "phi_rad": float(math.atan2(y[i], x[i])) if ok else None,
                        "status": int(st[i])})
        return out

    def project_points(self, doc: dict, points: ArrayLike) -> list[dict]:
        """``catamap project CALIB X Y --json`` for each ground point."""
        calib = calib_from_doc(doc)
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        with self.compute_lock:
            u, v, st = project.pixel_from_ground(calib, pts[:, 0], pts[:, 1])
        return [{"x_mm": float(pts[i, 0]), "y_mm": float(pts[i, 1]),
                 "u": float(u[i]) if math.isfinite(u[i]) else None,
                 "v": float(v[i]) if math.isfinite(v[i]) else None, "status": int(st[i])}
                for i in range(pts.shape[0])]

    # -- features -------------------------------------------------------------
    def features(self, iid: str, doc: dict) -> dict:
        """Rim, lens, body and posts found in the image, and the mask as a
        PNG (base64: red where pixels are ignored)."""
        calib = calib_from_doc(doc)

        def make():
            image = self.image(iid)["image"]
            f = find_features(image, calib if tuple(calib.image_size) == image.shape[1::-1] else None)
            d = f.to_dict()
            H, W = image.shape[:2]
            mask = mask_from_features((W, H), d)
            rgba = np.zeros((H, W, 4), np.uint8)
            rgba[mask == 0] = (255, 40, 40, 110)
            d["mask_png_base64"] = base64.b64encode(encode_png(rgba)).decode("ascii")
            d["mask_usable_fraction"] = float((mask > 0).mean())
            return d

        with self.compute_lock:
            return self.features_cache.get_or((iid, calib.to_yaml()), make)

    # -- jobs ------------------------------------------------------------------
    def start_job(self, kind: str, doc: dict, iid: str, field_name: str | None = None) -> Job:
        """Start the automatic mode (``autocal``: catamap.calibrate.pipeline.calibrate)
        or the field-line fit (``selfcal``: catamap.calibrate.pipeline.refine on
        the frame's features and the field model ``field_name``)."""
        calib = calib_from_doc(doc)
        image = self.image(iid)["image"]
        if kind == "autocal":
            target = _autocal_target(image, calib)
        elif kind == "selfcal":
            target = _selfcal_target(image, calib, self._field(field_name or "msl2023"))
        else:
            raise InputError(f"unknown job kind {kind!r} (expected autocal or selfcal)")
        job = Job(kind)
        self.jobs[job.id] = job

        def run():
            try:
                res = target(job)
                job.result = _job_result(res)
                job.progress, job.message, job.state = 1.0, "done", "done"
            except Exception as exc:  # shown in the page; the server keeps running
                job.error = f"{type(exc).__name__}: {exc}"
                job.state, job.message = "failed", "failed"
            finally:
                job.finished = time.time()

        threading.Thread(target=run, name=f"catamap-{kind}-{job.id}", daemon=True).start()
        return job


def _autocal_target(image, calib):
    """The automatic mode as a job body."""
    fn = pipeline.calibrate
    kwargs = {}
    if "compute_map" in inspect.signature(fn).parameters:
        kwargs["compute_map"] = False   # the page computes its own views
    return lambda job: _call_with_progress(fn, job, image, calib, **kwargs)


def _selfcal_target(image, calib, fld):
    """The field-line fit on the frame's features as a job body."""

    def target(job):
        job.report(0.0, "features")
        feats = find_features(image, calib)
        out = _call_with_progress(pipeline.refine, job, image, calib, feats, fld)
        last = out.fit
        extra = {}
        if last is not None and getattr(last, "poses", None):
            x, y, h = (float(t) for t in last.poses[0])
            extra["pose"] = {"field": fld.name, "x_mm": x, "y_mm": y, "heading_deg": math.degrees(h)}
            extra["cost_px"] = last.cost_px
        return out, extra

    return target


def _job_result(res) -> dict:
    """A job's return value -> {"calibration": doc, "report": {...}}."""
    calib = None
    report = {}
    if isinstance(res, calib_mod.Calibration):
        calib = res
    elif isinstance(res, tuple):
        for item in res:
            if isinstance(item, tuple):  # pipeline.refine's Refinement(calib, section, fit)
                item = next((i for i in item if isinstance(i, calib_mod.Calibration)), None)
            if isinstance(item, calib_mod.Calibration) and calib is None:
                calib = item
            elif isinstance(item, dict):
                report.update(item)
    elif isinstance(res, dict):
        calib = res.get("calibration") or res.get("calib")
        report = {k: v for k, v in res.items() if k not in ("calibration", "calib")}
    else:  # catamap.calibrate.pipeline.CalibrationResult and the like
        calib = getattr(res, "calibration", None) or getattr(res, "calib", None)
        for name in ("parameters", "features"):
            part = getattr(res, name, None)
            if hasattr(part, "to_dict"):
                report[name] = part.to_dict()
        if isinstance(getattr(res, "timings_ms", None), dict):
            report["timings_ms"] = {k: round(float(v), 1) for k, v in res.timings_ms.items()}
    if isinstance(calib, str):
        calib = calib_mod.loads(calib, "<job result>")
    if not isinstance(calib, calib_mod.Calibration):
        raise InputError("the job returned no calibration")
    return {"calibration": calib.to_dict(), "report": json.loads(json.dumps(report, default=_json_default))}


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist() if o.size <= 64 else f"array{o.shape}"
    return str(o)
