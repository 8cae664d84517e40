"""A small software rasteriser: triangles -> RGB image with numpy, and a PNG writer.

Why not OpenGL: pictures must be made on a fresh CI machine with only PyPI
packages and no display or GPU; OSMesa/EGL need system libraries. This is a
z-buffer with flat (per-triangle) shading, two-sided (mesh normals need not be
consistent), supersampled for smooth edges, with dark outlines where one mesh
meets another or the background so small parts stay readable.

Triangles are binned by their screen bounding-box size; each bin is rasterised
at once over a (triangles, box x box) pixel grid, so the Python loop runs over
bins and chunks, not triangles. Depth test: the largest 1/z wins (perspective-
correct depth interpolated in screen space).
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.viz.scene import Mesh

NEAR = 0.01  # [m] triangles with a vertex closer than this to the eye are dropped
CHUNK = 1 << 19  # candidate pixels per vectorised batch (bounds memory to ~100 MB)
BIG_SPAN = 128  # [px] triangles with a larger bounding box are drawn one by one
LIGHT = np.array([0.35, -0.45, 0.82])  # world direction towards the key light (unnormalised)
AMBIENT = 0.38
OUTLINE = 0.35  # outline pixels are this times their colour


@dataclass(frozen=True)
class Camera:
    """A pinhole camera. eye, target (3,) world [m]; up (3,); fov_deg: vertical field of
    view [deg]; width, height [px]."""

    eye: np.ndarray
    target: np.ndarray
    width: int
    height: int
    fov_deg: float = 35.0
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def rotation(self) -> np.ndarray:
        """(3, 3) world -> camera rotation; camera x right, y down, z forward."""
        f = np.asarray(self.target, float) - np.asarray(self.eye, float)
        f /= np.linalg.norm(f)
        r = np.cross(f, np.asarray(self.up, float))
        if np.linalg.norm(r) < 1e-9:  # looking straight along up
            r = np.cross(f, [0.0, 1.0, 0.0])
        r /= np.linalg.norm(r)
        d = np.cross(f, r)
        return np.stack([r, d, f])

    def focal(self) -> float:
        """Focal length [px]."""
        return (self.height / 2) / math.tan(math.radians(self.fov_deg) / 2)

    def project(self, pts: np.ndarray) -> np.ndarray:
        """World points (n, 3) -> (n, 3): pixel x, pixel y, depth z [m]."""
        pc = (np.asarray(pts, float) - self.eye) @ self.rotation().T
        z = pc[:, 2]
        zs = np.where(z > NEAR, z, NEAR)
        f = self.focal()
        return np.stack(
            [self.width / 2 + f * pc[:, 0] / zs, self.height / 2 + f * pc[:, 1] / zs, z], axis=1
        )

    def scaled(self, k: int) -> Camera:
        return Camera(self.eye, self.target, self.width * k, self.height * k, self.fov_deg, self.up)


def fit_camera(
    lo: np.ndarray,
    hi: np.ndarray,
    width: int,
    height: int,
    direction=(1.0, -0.85, 0.75),
    fov_deg: float = 35.0,
    margin: float = 1.08,
) -> Camera:
    """A camera looking at the box [lo, hi] (3,) [m] from ``direction`` (towards the eye),
    far enough that the box's bounding sphere fits the narrower field of view."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = (lo + hi) / 2
    r = max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    vfov = math.radians(fov_deg)
    hfov = 2 * math.atan(math.tan(vfov / 2) * width / height)
    dist = margin * r / math.sin(min(vfov, hfov) / 2)
    return Camera(c + d * dist, c, width, height, fov_deg)


def render(
    meshes: list[Mesh],
    camera: Camera,
    background=(0.96, 0.96, 0.97),
    supersample: int = 2,
    outlines: bool = True,
) -> np.ndarray:
    """Draw the meshes; returns (height, width, 3) uint8."""
    cam = camera.scaled(supersample)
    W, H = cam.width, cam.height
    V, F, rgb, obj = [], [], [], []
    off = 0
    for i, m in enumerate(meshes):
        if len(m.faces) == 0:
            continue
        V.append(m.vertices)
        F.append(m.faces + off)
        off += len(m.vertices)
        rgb.append(np.broadcast_to(np.asarray(m.rgb, float), (len(m.faces), 3)))
        obj.append(np.full(len(m.faces), i + 1, np.int32))
    bg = np.asarray(background, float)
    if not V:
        img = np.broadcast_to(bg, (H, W, 3))
        return _finish(img, supersample)
    verts = np.concatenate(V)
    faces = np.concatenate(F)
    colour = _shade(verts, faces, np.concatenate(rgb), cam)
    tri_obj = np.concatenate(obj)

    scr = cam.project(verts)[faces]  # (m, 3 vertices, [x, y, z])
    keep = (scr[:, :, 2] > NEAR).all(axis=1)
    x0 = np.ceil(scr[:, :, 0].min(axis=1) - 0.5)
    x1 = np.floor(scr[:, :, 0].max(axis=1) - 0.5)
    y0 = np.ceil(scr[:, :, 1].min(axis=1) - 0.5)
    y1 = np.floor(scr[:, :, 1].max(axis=1) - 0.5)
    keep &= (x1 >= 0) & (y1 >= 0) & (x0 <= W - 1) & (y0 <= H - 1) & (x1 >= x0) & (y1 >= y0)
    idx = np.nonzero(keep)[0]
    x0, y0 = np.clip(x0[idx], 0, W - 1), np.clip(y0[idx], 0, H - 1)
    x1, y1 = np.clip(x1[idx], 0, W - 1), np.clip(y1[idx], 0, H - 1)
    span = np.maximum(x1 - x0, y1 - y0) + 1

    zbuf = np.zeros(W * H)  # 1/z; 0 = background (infinitely far)
    tbuf = np.full(W * H, -1, np.int64)
    s = 1
    while s <= BIG_SPAN:
        sel = (span <= s) & (span > s // 2)
        if sel.any():
            _raster_bin(idx[sel], x0[sel], y0[sel], s, scr, W, H, zbuf, tbuf)
        s *= 2
    for j in np.nonzero(span > BIG_SPAN)[0]:
        _raster_big(idx[j], x0[j], y0[j], x1[j], y1[j], scr, W, H, zbuf, tbuf)

    img = np.empty((W * H, 3))
    hit = tbuf >= 0
    img[~hit] = bg
    img[hit] = colour[tbuf[hit]]
    img = img.reshape(H, W, 3)
    if outlines:
        ob = np.where(hit, tri_obj[np.maximum(tbuf, 0)], 0).reshape(H, W)
        edge = np.zeros((H, W), bool)
        edge[:, 1:] |= ob[:, 1:] != ob[:, :-1]
        edge[1:, :] |= ob[1:, :] != ob[:-1, :]
        w = max(1, supersample // 2)
        for _ in range(w - 1):  # thicken to about one output pixel
            edge[:, 1:] |= edge[:, :-1]
            edge[1:, :] |= edge[:-1, :]
        img[edge] *= OUTLINE
    return _finish(img, supersample)


def _finish(img: np.ndarray, k: int) -> np.ndarray:
    H, W = img.shape[0] // k, img.shape[1] // k
    small = img.reshape(H, k, W, k, 3).mean(axis=(1, 3))
    return np.clip(np.round(small * 255), 0, 255).astype(np.uint8)


def _shade(verts, faces, rgb, cam: Camera) -> np.ndarray:
    """Flat two-sided shading: ambient + key light + a headlight from the eye. (m, 3)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    key = LIGHT / np.linalg.norm(LIGHT)
    head = np.asarray(cam.eye, float) - np.asarray(cam.target, float)
    head /= np.linalg.norm(head)
    k = AMBIENT + 0.42 * np.abs(n @ key) + 0.25 * np.abs(n @ head)
    return np.clip(rgb * k[:, None], 0.0, 1.0)


def _raster_bin(tris, x0, y0, s, scr, W, H, zbuf, tbuf) -> None:
    """Rasterise triangles whose bounding box fits in s x s pixels (s <= BIG_SPAN)."""
    gy, gx = np.divmod(np.arange(s * s), s)
    per = max(1, CHUNK // (s * s))
    for k in range(0, len(tris), per):
        px = x0[k : k + per, None] + gx[None, :] + 0.5  # (n, s*s) pixel centres
        py = y0[k : k + per, None] + gy[None, :] + 0.5
        _fragments(tris[k : k + per], px, py, scr, W, H, zbuf, tbuf)


def _raster_big(t, x0, y0, x1, y1, scr, W, H, zbuf, tbuf) -> None:
    """Rasterise one large triangle over its bounding box, in bands of rows."""
    w = int(x1 - x0) + 1
    xs = np.arange(w) + x0 + 0.5
    band = max(1, CHUNK // w)
    for ya in range(int(y0), int(y1) + 1, band):
        ys = np.arange(ya, min(int(y1) + 1, ya + band)) + 0.5
        py, px = np.meshgrid(ys, xs, indexing="ij")
        _fragments(np.array([t]), px.reshape(1, -1), py.reshape(1, -1), scr, W, H, zbuf, tbuf)


def _fragments(t, px, py, scr, W, H, zbuf, tbuf) -> None:
    """Depth-test the pixel centres px, py (n, k) against triangles t (n,)."""
    P = scr[t]  # (n, 3, 3)
    ax, ay, az = P[:, 0, 0:1], P[:, 0, 1:2], P[:, 0, 2:3]
    bx, by, bz = P[:, 1, 0:1], P[:, 1, 1:2], P[:, 1, 2:3]
    cx, cy, cz = P[:, 2, 0:1], P[:, 2, 1:2], P[:, 2, 2:3]
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    ok = np.abs(area) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, area, 1.0), 0.0)
    w0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) * inv
    w1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) * inv
    w2 = 1.0 - w0 - w1
    inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0) & ok & (px < W) & (py < H)
    if not inside.any():
        return
    rows, cols = np.nonzero(inside)
    d = (w0 / az + w1 / bz + w2 / cz)[rows, cols]
    pix = py[rows, cols].astype(np.int64) * W + px[rows, cols].astype(np.int64)
    tri = t[rows]
    # the nearest fragment per pixel within the batch, then the depth test
    order = np.lexsort((-d, pix))
    pix, d, tri = pix[order], d[order], tri[order]
    first = np.ones(len(pix), bool)
    first[1:] = pix[1:] != pix[:-1]
    pix, d, tri = pix[first], d[first], tri[first]
    win = d > zbuf[pix]
    zbuf[pix[win]] = d[win]
    tbuf[pix[win]] = tri[win]


def write_png(path: str | Path, img: np.ndarray) -> None:
    """Write an (h, w, 3) uint8 image as an 8-bit RGB PNG (no filtering; zlib level 6)."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    h, w = img.shape[:2]
    raw = np.zeros((h, 1 + 3 * w), np.uint8)  # a zero filter byte before each row
    raw[:, 1:] = img.reshape(h, 3 * w)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    png = b"\x89PNG\r\n\x1a\n"
    png += chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
    png += chunk(b"IEND", b"")
    Path(path).write_bytes(png)


def read_png(path: str | Path) -> np.ndarray:
    """Read a PNG written by ``write_png`` (8-bit RGB, filter 0) -> (h, w, 3) uint8."""
    data = Path(path).read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG")
    pos, idat, w = 8, b"", 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, ctype = struct.unpack(">IIBB", body[:10])
            if (depth, ctype) != (8, 2):
                raise ValueError(f"{path}: only 8-bit RGB PNGs are read here")
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    if raw[:, 0].any():
        raise ValueError(f"{path}: filtered PNG rows are not supported by this reader")
    return raw[:, 1:].reshape(h, w, 3).copy()
