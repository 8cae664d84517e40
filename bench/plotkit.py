"""A line chart as an RGB array, in numpy alone (matplotlib is not a dependency): panels
of series against x with a log or linear y axis, gridlines, markers, a 5x7 pixel font for
the tick labels and short titles; written with planner.viz.raster.write_png."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# 5x7 glyphs, one string of 7 rows of 5 bits each; enough for ticks, titles and legends.
_GLYPHS = {
    "0": "01110100011001110101110011000101110", "1": "00100011000010000100001000010001110",
    "2": "01110100010000100010001000100011111", "3": "11111000100010000010000011000101110",
    "4": "00010001100101010010111110001000010", "5": "11111100001111000001000011000101110",
    "6": "00110010001000011110100011000101110", "7": "11111000010001000100010000100001000",
    "8": "01110100011000101110100011000101110", "9": "01110100011000101111000010001001100",
    ".": "00000000000000000000000000110001100", "-": "00000000000000011111000000000000000",
    " ": "0" * 35, "/": "00001000010001000100010001000010000",
    ":": "00000011000110000000011000110000000",
    "(": "00010001000100001000010000010000010", ")": "01000001000001000010000100010001000",
    "=": "00000000001111100000111110000000000", "<": "00010001000100010000010000010000010",
    ",": "00000000000000000000001100010001000", "%": "11000110010001000100010001001100011",
}  # fmt: skip
_LETTERS = {
    "A": "01110100011000111111100011000110001", "B": "11110100011000111110100011000111110",
    "C": "01110100011000010000100001000101110", "D": "11100100101000110001100011001011100",
    "E": "11111100001000011110100001000011111", "F": "11111100001000011110100001000010000",
    "G": "01110100011000010111100011000101111", "H": "10001100011000111111100011000110001",
    "I": "01110001000010000100001000010001110", "J": "00111000100001000010000101001001100",
    "K": "10001100101010011000101001001010001", "L": "10000100001000010000100001000011111",
    "M": "10001110111010110101100011000110001", "N": "10001100011100110101100111000110001",
    "O": "01110100011000110001100011000101110", "P": "11110100011000111110100001000010000",
    "Q": "01110100011000110001101011001001101", "R": "11110100011000111110101001001010001",
    "S": "01111100001000001110000010000111110", "T": "11111001000010000100001000010000100",
    "U": "10001100011000110001100011000101110", "V": "10001100011000110001100010101000100",
    "W": "10001100011000110101101011010101010", "X": "10001100010101000100010101000110001",
    "Y": "10001100010101000100001000010000100", "Z": "11111000010001000100010001000011111",
}  # fmt: skip
_GLYPHS.update(_LETTERS)
INK = np.array([40, 40, 40], np.uint8)
GRID = np.array([225, 225, 225], np.uint8)
TARGET = np.array([120, 120, 120], np.uint8)  # targets' dashed lines, apart from the series
COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14)]


def text(img: np.ndarray, x: int, y: int, s: str, scale: int = 1, rgb=INK) -> None:
    """Draw s (upper-cased; unknown characters as blanks) with its top-left at (x, y) [px]."""
    for i, ch in enumerate(s.upper()):
        bits = np.array([c == "1" for c in _GLYPHS.get(ch, _GLYPHS[" "])]).reshape(7, 5)
        big = np.kron(bits, np.ones((scale, scale), bool))
        x0 = x + i * 6 * scale
        h, w = big.shape
        if 0 <= y and y + h <= img.shape[0] and 0 <= x0 and x0 + w <= img.shape[1]:
            img[y : y + h, x0 : x0 + w][big] = rgb


def _line(img, x0, y0, x1, y1, rgb, width=2) -> None:
    n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
    xs = np.linspace(x0, x1, n).round().astype(int)
    ys = np.linspace(y0, y1, n).round().astype(int)
    for dx in range(-(width // 2), width - width // 2):
        for dy in range(-(width // 2), width - width // 2):
            ok = (
                (ys + dy >= 0)
                & (ys + dy < img.shape[0])
                & (xs + dx >= 0)
                & (xs + dx < img.shape[1])
            )
            img[ys[ok] + dy, xs[ok] + dx] = rgb


@dataclass
class Panel:
    """One chart: series = [(label, xs, ys)] (ys > 0 on a log axis; None: a gap);
    hlines = [(label, y)] drawn dashed (targets)."""

    title: str
    xlabel: str
    ylabel: str
    series: list[tuple[str, list[float], list[float | None]]]
    log_y: bool = True
    hlines: list[tuple[str, float]] = field(default_factory=list)


def _ticks(lo: float, hi: float, log: bool) -> list[float]:
    if log:
        return [10.0**k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)]
    step = 10 ** math.floor(math.log10(max(hi - lo, 1e-9)))
    if (hi - lo) / step < 4:
        step /= 2
    return list(np.arange(math.floor(lo / step) * step, hi + step * 0.999, step))


def draw_panel(img: np.ndarray, box: tuple[int, int, int, int], p: Panel) -> None:
    """Draw p into img's box (x0, y0, x1, y1) [px]."""
    bx0, by0, bx1, by1 = box
    x0, y0, x1, y1 = bx0 + 60, by0 + 30, bx1 - 10, by1 - 40
    xs_all = [x for _, xs, _ in p.series for x in xs]
    ys_all = [y for _, _, ys in p.series for y in ys if y] + [y for _, y in p.hlines]
    xlo, xhi = min(xs_all), max(xs_all)
    ylo, yhi = min(ys_all), max(ys_all)
    if p.log_y:
        ylo, yhi = 10 ** math.floor(math.log10(ylo)), 10 ** math.ceil(math.log10(yhi))
    else:
        ylo, yhi = 0.0, yhi * 1.1

    def fy(v: float) -> float:
        if p.log_y:
            t = (math.log10(v) - math.log10(ylo)) / (math.log10(yhi) - math.log10(ylo))
        else:
            t = (v - ylo) / (yhi - ylo)
        return y1 - t * (y1 - y0)

    def fx(v: float) -> float:
        return x0 + (v - xlo) / max(xhi - xlo, 1e-9) * (x1 - x0)

    for t in _ticks(ylo, yhi, p.log_y):
        if ylo <= t <= yhi:
            _line(img, x0, fy(t), x1, fy(t), GRID, 1)
            lab = f"{t:g}"
            text(img, x0 - 6 * len(lab) - 4, int(fy(t)) - 3, lab)
    for t in sorted(set(xs_all)):
        _line(img, fx(t), y0, fx(t), y1, GRID, 1)
        text(img, int(fx(t)) - 3 * len(f"{t:g}"), y1 + 6, f"{t:g}")
    _line(img, x0, y1, x1, y1, INK, 1)
    _line(img, x0, y0, x0, y1, INK, 1)
    text(img, x0, by0 + 8, p.title, 2)
    text(img, (x0 + x1) // 2 - 3 * len(p.xlabel), y1 + 20, p.xlabel)
    text(img, bx0 + 4, y0 - 12, p.ylabel)
    for label, y in p.hlines:
        rgb = TARGET
        for s in np.arange(x0, x1, 12):
            _line(img, s, fy(y), min(s + 6, x1), fy(y), rgb, 1)
        text(img, x1 - 6 * len(label) - 2, int(fy(y)) - 10, label, rgb=rgb)
    for k, (label, xs, ys) in enumerate(p.series):
        rgb = COLOURS[k % len(COLOURS)]
        pts = [(fx(x), fy(y)) for x, y in zip(xs, ys, strict=True) if y]
        for (ax, ay), (cx, cy) in zip(pts, pts[1:], strict=False):
            _line(img, ax, ay, cx, cy, rgb, 2)
        for ax, ay in pts:
            img[int(ay) - 3 : int(ay) + 4, int(ax) - 3 : int(ax) + 4] = rgb
        text(img, x0 + 8, y0 + 4 + 12 * k, label, rgb=rgb)


def chart(panels: list[Panel], width: int = 560, height: int = 380, cols: int = 2) -> np.ndarray:
    """(H, W, 3) uint8 image of the panels on a grid of ``cols`` columns."""
    rows = math.ceil(len(panels) / cols)
    img = np.full((rows * height, cols * width, 3), 255, np.uint8)
    for i, p in enumerate(panels):
        r, c = divmod(i, cols)
        draw_panel(img, (c * width, r * height, (c + 1) * width, (r + 1) * height), p)
    return img
