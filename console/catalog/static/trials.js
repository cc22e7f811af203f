// mipexo Trials page: list, filter, sort, notes, files, Rerun viewer, compare two trials.
"use strict";
const $ = id => document.getElementById(id);
const COLUMNS = [
  ["id", "trial"], ["subject", "subject"], ["session_id", "session"], ["started", "started"], ["controllers", "controller"],
  ["leg", "leg"], ["pilot", "pilot"], ["status", "status"], ["duration", "duration (s)"], ["rmse", "RMSE (rad)"],
  ["tau_h_rms", "RMS τ_h (N·m)"], ["tau_h_peak", "peak τ_h (N·m)"], ["predictor_start", "predictor"], ["notes", "notes"],
];
const NUMERIC = new Set(["duration", "rmse", "tau_h_rms", "tau_h_peak", "started", "session_id"]);
let trials = [], selected = [], sortKey = "started", current = null;

async function api(path, opts) {
  const r = await fetch(path, opts);
  if (!r.ok) { let msg = r.status + ""; try { msg = (await r.json()).detail || msg; } catch (e) {} throw new Error(typeof msg === "string" ? msg : JSON.stringify(msg)); }
  return r.status === 204 ? null : r.json();
}
function value(t, key) {
  if (key.startsWith("metrics.")) { const k = key.slice(8); return t.metrics ? t.metrics[k] : null; }
  if (key === "controllers") return (t.controllers && t.controllers.length ? t.controllers : [t.controller]).join("+");
  return t[key];
}
function cell(t, key) {
  const v = value(t, key);
  if (v == null) return "—";
  if (key === "started") return new Date(v * 1000).toLocaleString();
  if (key === "duration") return v.toFixed(1);
  if (typeof v === "number" && !Number.isInteger(v)) return Math.abs(v) < 1e-2 ? v.toExponential(3) : v.toPrecision(4);
  return String(v);
}
function metricKeys() {
  const keys = new Set();
  for (const t of trials) if (t.metrics) for (const [k, v] of Object.entries(t.metrics)) if (typeof v === "number") keys.add(k);
  return [...keys].sort();
}
function fillSort() {
  const sel = $("f-sort"), keep = sel.value || sortKey;
  const opts = COLUMNS.map(([k, l]) => [k, l]).concat(metricKeys().map(k => ["metrics." + k, "metric: " + k]));
  sel.replaceChildren(...opts.map(([k, l]) => { const o = document.createElement("option"); o.value = k; o.textContent = l; return o; }));
  sel.value = opts.some(([k]) => k === keep) ? keep : "started";
  sortKey = sel.value;
}
function sorted() {
  const desc = $("f-desc").checked, k = sortKey;
  return [...trials].sort((a, b) => {
    const va = value(a, k), vb = value(b, k);
    if (va == null && vb == null) return 0; if (va == null) return 1; if (vb == null) return -1;
    const c = (typeof va === "number" && typeof vb === "number") ? va - vb : String(va).localeCompare(String(vb));
    return desc ? -c : c;
  });
}
function render() {
  const head = $("trials").tHead.rows[0];
  head.replaceChildren(document.createElement("th"), ...COLUMNS.map(([k, l]) => {
    const th = document.createElement("th"); th.textContent = l; th.dataset.key = k;
    if (k === sortKey) th.className = "sorted" + ($("f-desc").checked ? "" : " asc");
    th.onclick = () => { if (sortKey === k) $("f-desc").checked = !$("f-desc").checked; sortKey = k; $("f-sort").value = k; render(); };
    return th;
  }));
  const body = $("trials").tBodies[0];
  body.replaceChildren(...sorted().map(t => {
    const tr = document.createElement("tr"); tr.dataset.id = t.id;
    if (current === t.id) tr.className = "current";
    const box = document.createElement("input"); box.type = "checkbox"; box.className = "pick"; box.checked = selected.includes(t.id);
    box.onclick = ev => { ev.stopPropagation(); pick(t.id, box.checked); };
    const td0 = document.createElement("td"); td0.appendChild(box); tr.appendChild(td0);
    for (const [k] of COLUMNS) {
      const td = document.createElement("td"); td.textContent = cell(t, k); td.dataset.key = k;
      if (NUMERIC.has(k) && k !== "started") td.className = "num";
      if (k === "status") td.className = "status-" + t.status;
      tr.appendChild(td);
    }
    tr.onclick = () => showTrial(t.id);
    return tr;
  }));
  $("empty").hidden = trials.length > 0;
}
function pick(id, on) {
  selected = selected.filter(x => x !== id);
  if (on) { selected.push(id); if (selected.length > 2) selected.shift(); }
  $("compare-btn").disabled = selected.length !== 2;
  $("compare-btn").textContent = `Compare selected (${selected.length}/2)`;
  render();
}
async function load() {
  const q = new URLSearchParams();
  for (const [f, k] of [["f-subject", "subject"], ["f-session", "session"], ["f-date", "date"], ["f-controller", "controller"], ["f-status", "status"]])
    if ($(f).value) q.set(k, $(f).value);
  try { trials = await api("/api/trials?" + q); } catch (e) { $("catalog-status").textContent = "catalogue: " + e.message; trials = []; }
  fillSort(); render();
}
async function loadChoices() {
  try {
    const st = await api("/api/catalog");
    $("catalog-status").textContent = st.ok ? `${st.path} · schema v${st.schema_version}` + (st.recovered && st.recovered.length ? ` · ${st.recovered.length} interrupted trial(s) recovered` : "") : "catalogue unavailable: " + st.error;
    const subs = await api("/api/subjects"), sess = await api("/api/sessions");
    const act = sess.find(x => x.id === st.active_session);
    $("active-session").textContent = act ? `session #${act.id} · ${act.subject || "no subject"} · ${act.date}${act.operator ? " · " + act.operator : ""}` : "no session";
    $("s-subject").replaceChildren(...subs.map(s => new Option(s.code, s.code)));
    $("f-subject").replaceChildren(new Option("all", ""), ...subs.map(s => new Option(s.code + (s.name ? " · " + s.name : ""), s.code)));
    $("f-session").replaceChildren(new Option("all", ""), ...sess.map(s => new Option(`#${s.id} ${s.date} ${s.subject || ""} ${s.operator || ""}`.trim(), s.id)));
  } catch (e) { $("catalog-status").textContent = "catalogue: " + e.message; }
}
function timePlots(series, elA, elT, title) {
  const s = series, t = s.t;
  linePlot(elA, [
    {x: t, y: s.theta_h, color: "#969696", label: "θ_h (pilot)", width: 2},
    {x: t, y: s.theta, color: "#1f77b4", label: "θ (exoskeleton)"},
    {x: t, y: s.theta_hat, color: "#ff7f0e", label: "θ̂_h (predicted)", dash: "5 3"},
  ], {title: title + " angles", xlabel: "t (s)", ylabel: "rad"});
  linePlot(elT, [{x: t, y: s.tau_h, color: "#d62728", label: "τ_h"}], {title: title + " interaction torque", xlabel: "t (s)", ylabel: "N·m"});
  const err = s.theta_h.map((v, i) => (v == null || s.theta[i] == null) ? null : v - s.theta[i]);
  linePlot($("d-plot-err"), [{x: t, y: err, color: "#1f77b4", label: "θ_h − θ"}], {title: "tracking error", xlabel: "t (s)", ylabel: "rad"});
}
async function showTrial(id) {
  current = id; render();
  const t = await api("/api/trials/" + encodeURIComponent(id));
  $("detail").hidden = false;
  $("d-title").textContent = `${t.id} · ${t.status} · ${(t.controllers || []).join("+") || t.controller} · ${t.leg} leg · ${t.pilot} pilot · predictor ${t.predictor_start}`;
  $("d-notes").value = t.notes || ""; $("d-notes-msg").textContent = "";
  $("d-files").replaceChildren(...t.files.map(f => {
    const li = document.createElement("li"), a = document.createElement("a");
    a.href = `/api/trials/${encodeURIComponent(id)}/files/${f.id}`; a.textContent = f.path.split("/").pop(); a.setAttribute("download", "");
    li.append(a, ` · ${f.kind} · ${f.bytes != null ? (f.bytes / 1024).toFixed(1) + " KiB" : "?"} · sha256 ${f.sha256 ? f.sha256.slice(0, 12) + "…" : "pending"}`);
    return li;
  }));
  const m = t.metrics || {};
  $("d-metrics").replaceChildren(...Object.entries(m).filter(([, v]) => typeof v === "number").map(([k, v]) => {
    const tr = document.createElement("tr"); tr.innerHTML = `<th>${k}</th><td>${v.toPrecision(4)}</td>`; return tr;
  }));
  const ev = t.gain_changes.map(g => [g.time, `${g.source}: ${g.name} ${g.old} → ${g.new}`]).concat(t.events.map(e => [e.time, `[${e.kind}] ${e.source}: ${e.text}`]));
  ev.sort((a, b) => a[0] - b[0]);
  $("d-events").replaceChildren(...ev.map(([tt, s]) => { const li = document.createElement("li"); li.textContent = new Date(tt * 1000).toLocaleTimeString() + " " + s; return li; }));
  $("d-rerun-link").hidden = true; $("d-rerun-msg").textContent = "";
  try { const d = await api(`/api/trials/${encodeURIComponent(id)}/series`); timePlots(d.series, $("d-plot-angle"), $("d-plot-tau"), ""); }
  catch (e) { $("d-plot-angle").textContent = "no recording: " + e.message; $("d-plot-tau").replaceChildren(); }
}
function curveOf(side, which) {
  const c = side.curves;
  if (!c) return null;
  return which === "mean" ? c.mean : c.cycles[+which];
}
let compared = null;
function drawCompare() {
  const which = $("c-cycle").value, A = compared.a, B = compared.b, ph = (A.curves || B.curves).phase;
  const ca = curveOf(A, which) || {}, cb = curveOf(B, which) || {};
  linePlot($("c-plot-angle"), [
    {x: ph, y: ca.theta_h || [], color: "#9ecae1", label: "A θ_h", dash: "4 3"}, {x: ph, y: ca.theta || [], color: "#1f77b4", label: "A θ"},
    {x: ph, y: cb.theta_h || [], color: "#fcbba1", label: "B θ_h", dash: "4 3"}, {x: ph, y: cb.theta || [], color: "#d62728", label: "B θ"},
  ], {title: "angle per gait cycle", xlabel: "gait phase", ylabel: "rad"});
  linePlot($("c-plot-tau"), [
    {x: ph, y: ca.tau_h || [], color: "#1f77b4", label: "A τ_h"}, {x: ph, y: cb.tau_h || [], color: "#d62728", label: "B τ_h"},
  ], {title: "τ_h per gait cycle", xlabel: "gait phase", ylabel: "N·m"});
}
async function compare() {
  const [a, b] = selected;
  compared = await api(`/api/trials/compare?a=${encodeURIComponent(a)}&b=${encodeURIComponent(b)}`);
  $("compare").hidden = false;
  $("c-title").textContent = `Compare A = ${a} · B = ${b}`;
  const n = Math.min(...[compared.a, compared.b].map(s => s.curves ? s.curves.cycles.length : 0));
  $("c-cycle").replaceChildren(new Option("mean of all cycles", "mean"), ...Array.from({length: n}, (_, i) => new Option(`cycle ${i + 1}`, i)));
  drawCompare();
  const ma = compared.a.trial.metrics || {}, mb = compared.b.trial.metrics || {};
  const keys = [...new Set([...Object.keys(ma), ...Object.keys(mb)])].filter(k => typeof (ma[k] ?? mb[k]) === "number");
  const rows = [["", "A", "B", "B / A"], ["controller", compared.a.trial.controller, compared.b.trial.controller, ""], ["cycles", (ma.cycles || []).length, (mb.cycles || []).length, ""]];
  for (const k of keys) rows.push([k, ma[k], mb[k], (ma[k] && mb[k] != null) ? mb[k] / ma[k] : null]);
  $("c-metrics").replaceChildren(...rows.map((r, i) => {
    const tr = document.createElement("tr"); tr.dataset.metric = r[0];
    r.forEach((v, j) => { const td = document.createElement(i === 0 || j === 0 ? "th" : "td"); td.textContent = typeof v === "number" ? v.toPrecision(4) : (v ?? "—"); tr.appendChild(td); });
    return tr;
  }));
}
$("c-cycle").onchange = drawCompare;
$("compare-btn").onclick = () => compare().catch(e => alert(e.message));
$("f-sort").onchange = () => { sortKey = $("f-sort").value; render(); };
$("f-desc").onchange = render;
for (const f of ["f-subject", "f-session", "f-date", "f-controller", "f-status"]) $(f).onchange = load;
$("d-notes-save").onclick = async () => {
  try { await api(`/api/trials/${encodeURIComponent(current)}/notes`, {method: "PUT", headers: {"content-type": "application/json"}, body: JSON.stringify({notes: $("d-notes").value})});
        await load(); $("d-notes-msg").textContent = "saved"; }
  catch (e) { $("d-notes-msg").textContent = e.message; }
};
$("d-open-rerun").onclick = async () => {
  $("d-rerun-msg").textContent = "starting the Rerun web viewer…";
  try { const r = await api(`/api/trials/${encodeURIComponent(current)}/viewer`, {method: "POST"});
        const a = $("d-rerun-link"); a.href = r.url; a.hidden = false; a.textContent = "Rerun web viewer ↗"; $("d-rerun-msg").textContent = "";
        window.open(r.url, "_blank"); }
  catch (e) { $("d-rerun-msg").textContent = e.message; }
};
$("s-add").onclick = async () => {
  try { await api("/api/subjects", {method: "POST", headers: {"content-type": "application/json"}, body: JSON.stringify({code: $("s-code").value})});
        await loadChoices(); $("s-subject").value = $("s-code").value; $("s-msg").textContent = "subject added"; }
  catch (e) { $("s-msg").textContent = e.message; }
};
$("s-start").onclick = async () => {
  try { await api("/api/sessions", {method: "POST", headers: {"content-type": "application/json"}, body: JSON.stringify({subject: $("s-subject").value || null, operator: $("s-operator").value})});
        await loadChoices(); $("s-msg").textContent = "session started"; }
  catch (e) { $("s-msg").textContent = e.message; }
};
loadChoices().then(load);
