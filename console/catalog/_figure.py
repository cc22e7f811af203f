"""A small line-plot figure drawn twice from one description: as SVG (for HTML) and with Pillow (PNG).

Enough for a trial report -- panels of lines against a shared x, vertical event
markers with labels, axis ticks -- without a plotting library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from html import escape

import numpy as np

__all__ = ["Panel", "Line", "Marker", "svg", "png"]


@dataclass
class Line:
    x: np.ndarray
    y: np.ndarray
    color: tuple[int, int, int]
    label: str = ""
    width: float = 1.5
    dashed: bool = False


@dataclass
class Marker:
    """A vertical line at ``x`` (an event, a gain change), labelled."""

    x: float
    label: str
    color: tuple[int, int, int] = (120, 120, 120)


@dataclass
class Panel:
    title: str
    xlabel: str
    ylabel: str
    lines: list[Line] = field(default_factory=list)
    markers: list[Marker] = field(default_factory=list)


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not hi > lo:
        hi = lo + 1.0
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(k * mag for k in (1, 2, 5, 10) if k * mag >= raw)
    v = math.ceil(lo / step) * step
    out = []
    while v <= hi + 1e-9 * step:
        out.append(round(v, 12))
        v += step
    return out


def _fmt(v: float) -> str:
    a = abs(v)
    return f"{v:.1e}" if a and (a < 1e-3 or a >= 1e4) else f"{v:.3g}"


class _Frame:
    """Panel geometry: data -> pixel transforms."""

    M = (64, 14, 26, 40)  # left, right, top, bottom

    def __init__(self, p: Panel, x0: int, y0: int, w: int, h: int) -> None:
        self.p = p
        xs = np.concatenate([ln.x[np.isfinite(ln.y)] for ln in p.lines] or [np.zeros(1)])
        ys = np.concatenate([ln.y[np.isfinite(ln.y)] for ln in p.lines] or [np.zeros(1)])
        self.xlo, self.xhi = (float(xs.min()), float(xs.max())) if len(xs) else (0.0, 1.0)
        self.ylo, self.yhi = (float(ys.min()), float(ys.max())) if len(ys) else (0.0, 1.0)
        if self.xhi <= self.xlo:
            self.xhi = self.xlo + 1.0
        if self.yhi <= self.ylo:
            self.ylo, self.yhi = self.ylo - 1.0, self.yhi + 1.0
        pad = 0.05 * (self.yhi - self.ylo)
        self.ylo, self.yhi = self.ylo - pad, self.yhi + pad
        l, r, t, b = self.M
        self.L, self.R, self.T, self.B = x0 + l, x0 + w - r, y0 + t, y0 + h - b
        self.x0, self.y0, self.w, self.h = x0, y0, w, h

    def X(self, x):
        return self.L + (np.asarray(x, float) - self.xlo) / (self.xhi - self.xlo) * (self.R - self.L)

    def Y(self, y):
        return self.B - (np.asarray(y, float) - self.ylo) / (self.yhi - self.ylo) * (self.B - self.T)


def _runs(ln: Line, f: _Frame, max_points: int = 2000):
    """Pixel polylines of a line, split at non-finite values, decimated to about ``max_points``."""
    step = max(1, len(ln.x) // max_points)
    x, y = ln.x[::step], ln.y[::step]
    ok = np.isfinite(y) & np.isfinite(x)
    X, Y = f.X(np.where(ok, x, 0)), f.Y(np.where(ok, y, 0))
    run: list[tuple[float, float]] = []
    for i in range(len(x)):
        if ok[i]:
            run.append((float(X[i]), float(Y[i])))
        elif run:
            yield run
            run = []
    if run:
        yield run


def _layout(panels: list[Panel], width: int, panel_h: int, cols: int):
    rows = math.ceil(len(panels) / cols)
    w = width // cols
    return [_Frame(p, (i % cols) * w, (i // cols) * panel_h, w, panel_h) for i, p in enumerate(panels)], rows * panel_h


def svg(panels: list[Panel], *, width: int = 1100, panel_h: int = 280, cols: int = 2) -> str:
    """The figure as an inline SVG document."""
    frames, height = _layout(panels, width, panel_h, cols)
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif">']
    rgb = lambda c: f"rgb({c[0]},{c[1]},{c[2]})"  # noqa: E731
    for f in frames:
        p = f.p
        out.append(f'<text x="{(f.L + f.R) / 2:.0f}" y="{f.y0 + 16}" text-anchor="middle" font-size="13" font-weight="600">{escape(p.title)}</text>')
        for v in _ticks(f.ylo, f.yhi):
            y = float(f.Y(v))
            out.append(f'<line x1="{f.L}" x2="{f.R}" y1="{y:.1f}" y2="{y:.1f}" stroke="#eee"/><text x="{f.L - 4}" y="{y + 4:.1f}" text-anchor="end" font-size="11">{_fmt(v)}</text>')
        for v in _ticks(f.xlo, f.xhi, 6):
            x = float(f.X(v))
            out.append(f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{f.T}" y2="{f.B}" stroke="#eee"/><text x="{x:.1f}" y="{f.B + 14}" text-anchor="middle" font-size="11">{_fmt(v)}</text>')
        for i, m in enumerate(p.markers):
            x = float(f.X(m.x))
            out.append(f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{f.T}" y2="{f.B}" stroke="{rgb(m.color)}" stroke-dasharray="3 3"><title>{escape(m.label)}</title></line>')
            out.append(f'<text x="{x + 2:.1f}" y="{f.T + 10 + 10 * (i % 5)}" font-size="9" fill="{rgb(m.color)}">{escape(m.label[:28])}</text>')
        for ln in p.lines:
            for run in _runs(ln, f):
                pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in run)
                dash = ' stroke-dasharray="5 3"' if ln.dashed else ""
                out.append(f'<polyline points="{pts}" fill="none" stroke="{rgb(ln.color)}" stroke-width="{ln.width}"{dash}/>')
        ly = f.T + 14
        for ln in p.lines:
            if ln.label:
                out.append(f'<text x="{f.R - 6}" y="{ly}" text-anchor="end" font-size="11" fill="{rgb(ln.color)}">{escape(ln.label)}</text>')
                ly += 13
        out.append(f'<rect x="{f.L}" y="{f.T}" width="{f.R - f.L}" height="{f.B - f.T}" fill="none" stroke="#999"/>')
        out.append(f'<text x="{(f.L + f.R) / 2:.0f}" y="{f.y0 + f.h - 6}" text-anchor="middle" font-size="12">{escape(p.xlabel)}</text>')
        cy = (f.T + f.B) / 2
        out.append(f'<text x="{f.x0 + 14}" y="{cy:.0f}" text-anchor="middle" font-size="12" transform="rotate(-90 {f.x0 + 14} {cy:.0f})">{escape(p.ylabel)}</text>')
    out.append("</svg>")
    return "\n".join(out)


def png(panels: list[Panel], path, *, width: int = 1100, panel_h: int = 280, cols: int = 2) -> None:
    """The figure as a PNG file (Pillow, its default bitmap font)."""
    from PIL import Image, ImageDraw

    frames, height = _layout(panels, width, panel_h, cols)
    img = Image.new("RGB", (width, height), "white")
    d = ImageDraw.Draw(img)
    for f in frames:
        p = f.p
        d.text(((f.L + f.R) / 2, f.y0 + 6), p.title, fill="black", anchor="mt")
        for v in _ticks(f.ylo, f.yhi):
            y = float(f.Y(v))
            d.line([(f.L, y), (f.R, y)], fill=(235, 235, 235))
            d.text((f.L - 4, y), _fmt(v), fill="black", anchor="rm")
        for v in _ticks(f.xlo, f.xhi, 6):
            x = float(f.X(v))
            d.line([(x, f.T), (x, f.B)], fill=(235, 235, 235))
            d.text((x, f.B + 4), _fmt(v), fill="black", anchor="mt")
        for i, m in enumerate(p.markers):
            x = float(f.X(m.x))
            for y in range(int(f.T), int(f.B), 6):
                d.line([(x, y), (x, min(y + 3, f.B))], fill=m.color)
            d.text((x + 2, f.T + 2 + 11 * (i % 5)), m.label[:24], fill=m.color)
        for ln in p.lines:
            for run in _runs(ln, f):
                if len(run) > 1:
                    d.line(run, fill=ln.color, width=max(1, round(ln.width)))
        ly = f.T + 4
        for ln in p.lines:
            if ln.label:
                d.text((f.R - 6, ly), ln.label, fill=ln.color, anchor="ra")
                ly += 12
        d.rectangle([f.L, f.T, f.R, f.B], outline=(150, 150, 150))
        d.text(((f.L + f.R) / 2, f.y0 + f.h - 14), p.xlabel, fill="black", anchor="mt")
        d.text((f.x0 + 4, f.T - 12), p.ylabel, fill="black")
    img.save(path, format="PNG")
