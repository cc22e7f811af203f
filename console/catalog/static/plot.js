// mipexo: a small SVG line plot (no dependencies).  linePlot(el, series, opts)
// series: [{x: [...], y: [...], color, label, dash, width}]; opts: {title, xlabel, ylabel, width, height}
"use strict";
function niceTicks(lo, hi, n) {
  if (!(hi > lo)) { hi = lo + 1; }
  const raw = (hi - lo) / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map(k => k * mag).find(s => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-12 * step; v += step) out.push(+v.toPrecision(12));
  return out;
}
function fmt(v) { const a = Math.abs(v); return (a !== 0 && (a < 1e-3 || a >= 1e4)) ? v.toExponential(1) : +v.toPrecision(3) + ""; }
function linePlot(el, series, opts) {
  const W = opts.width || 520, H = opts.height || 260, m = {l: 62, r: 12, t: 24, b: 40};
  let xs = [], ys = [];
  for (const s of series) s.x.forEach((x, i) => { const y = s.y[i]; if (x != null && y != null && isFinite(x) && isFinite(y)) { xs.push(x); ys.push(y); } });
  const NS = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(NS, "svg");
  svg.setAttribute("width", W); svg.setAttribute("height", H); svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const add = (tag, attrs, text) => { const e = document.createElementNS(NS, tag); for (const k in attrs) e.setAttribute(k, attrs[k]); if (text != null) e.textContent = text; svg.appendChild(e); return e; };
  add("text", {x: W / 2, y: 15, "text-anchor": "middle", "font-size": 13, "font-weight": 600}, opts.title || "");
  if (!xs.length) { add("text", {x: W / 2, y: H / 2, "text-anchor": "middle", fill: "#777"}, "no data"); el.replaceChildren(svg); return svg; }
  let x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  if (y1 === y0) { y0 -= 1; y1 += 1; }
  const pad = 0.05 * (y1 - y0); y0 -= pad; y1 += pad; if (x1 === x0) x1 = x0 + 1;
  const X = x => m.l + (x - x0) / (x1 - x0) * (W - m.l - m.r), Y = y => H - m.b - (y - y0) / (y1 - y0) * (H - m.t - m.b);
  for (const v of niceTicks(y0, y1, 5)) {
    add("line", {x1: m.l, x2: W - m.r, y1: Y(v), y2: Y(v), stroke: "#eee"});
    add("text", {x: m.l - 4, y: Y(v) + 4, "text-anchor": "end", "font-size": 11}, fmt(v));
  }
  for (const v of niceTicks(x0, x1, 6)) {
    add("line", {x1: X(v), x2: X(v), y1: m.t, y2: H - m.b, stroke: "#eee"});
    add("text", {x: X(v), y: H - m.b + 14, "text-anchor": "middle", "font-size": 11}, fmt(v));
  }
  add("rect", {x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b, fill: "none", stroke: "#999"});
  add("text", {x: (m.l + W - m.r) / 2, y: H - 6, "text-anchor": "middle", "font-size": 12}, opts.xlabel || "");
  add("text", {x: 14, y: (m.t + H - m.b) / 2, "text-anchor": "middle", "font-size": 12, transform: `rotate(-90 14 ${(m.t + H - m.b) / 2})`}, opts.ylabel || "");
  let ly = m.t + 14;
  for (const s of series) {
    let d = "", pen = false;
    s.x.forEach((x, i) => { const y = s.y[i]; if (x == null || y == null || !isFinite(y)) { pen = false; return; } d += (pen ? "L" : "M") + X(x).toFixed(1) + " " + Y(y).toFixed(1); pen = true; });
    const p = add("path", {d, fill: "none", stroke: s.color || "#333", "stroke-width": s.width || 1.5});
    if (s.dash) p.setAttribute("stroke-dasharray", s.dash);
    p.setAttribute("data-label", s.label || "");
    if (s.label) { add("text", {x: W - m.r - 6, y: ly, "text-anchor": "end", "font-size": 11, fill: s.color || "#333"}, s.label); ly += 13; }
  }
  el.replaceChildren(svg);
  return svg;
}
