// usdbrdf editor: the page over the JSON API of brdf_usd/editor/http.py (no dependencies).
// State = what `usdbrdf edit` takes: {prim, model, set, hue, saturation, lightness, blend,
// transfer}, plus `library` (true: through the editor's library, as `--library`) and, for an
// interpolated material, `t` ({parameter: t}, 0 = A, 1 = B: the t sliders drive the edit).
"use strict";

const $ = (id) => document.getElementById(id);
const SVG = "http://www.w3.org/2000/svg";
const LOG_STEPS = 1000;
// offset sliders (saturation, lightness) run over [-TRACK, TRACK]: 0 at the centre, each half
// mapped linearly onto its side of the offset's range (the ranges are not symmetric)
const TRACK = 1000;
const CHECK_IDLE_MS = 150;
// ?size=N in the page's URL: previews of N pixels (default: the server's)
const SIZE = Number.parseInt(new URLSearchParams(location.search).get("size"), 10) || null; // the verdict and slice are asked for once the sliders rest
let material = null; // GET /api/material reply
let state = null; // the state being edited
let history = {states: [], pos: -1}; // committed states of this material, for undo/redo
let inFlight = false;
let again = false;
let seq = 0;
let lastInput = null; // performance.now() timebase: the earliest input event not yet sent
let checkTimer = null;
let checkAbort = null;
let checkSeq = 0;
// slider move -> new preview decoded on screen, in ms (read by `usdbrdf bench --area editor`)
window.editorLatency = [];
// the state being edited, for `usdbrdf bench --area editor`'s baseline (a copy)
window.editorState = () => clone(state);

function clone(x) { return JSON.parse(JSON.stringify(x)); }
function fmt(v) { return Math.abs(v) >= 1000 || (v !== 0 && Math.abs(v) < 0.001) ? v.toExponential(3) : (+v.toFixed(4)).toString(); }
// `digits` significant digits (no exponent between 1e-3 and 1e4)
function sig(v, digits = 3) {
  if (!Number.isFinite(v)) return String(v);
  if (v === 0) return "0";
  if (Math.abs(v) >= 1e4 || Math.abs(v) < 1e-3) return v.toExponential(digits - 1);
  return String(+v.toPrecision(digits));
}
function signed(v, decimals) { const s = v.toFixed(decimals); return v > 0 ? `+${s}` : (+s === 0 ? (0).toFixed(decimals) : s); }
function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "text") e.textContent = v; else e.setAttribute(k, v);
  }
  for (const c of children) if (c) e.append(c);
  return e;
}
function svg(tag, attrs) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  return e;
}

async function api(path, body, signal) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body),
    signal};
  const r = await fetch(path, opts);
  const data = await r.json().catch(() => ({error: `${path}: HTTP ${r.status}`}));
  if (!r.ok) throw new Error(data.error || `${path}: HTTP ${r.status}`);
  return data;
}

function showError(err) {
  const box = $("error");
  box.hidden = !err;
  box.textContent = err ? String(err.message || err) : "";
}

// -- materials --------------------------------------------------------------------------------

async function loadMaterials() {
  const data = await api("/api/materials");
  $("stage").textContent = data.stage;
  const list = $("materials");
  list.replaceChildren();
  for (const m of data.materials) {
    const note = m.problem ? "needs a fit" : (m.edited ? `edited (${m.edit_model})` : m.models.join(", "));
    const b = el("button", {type: "button", "data-prim": m.path, title: m.problem || m.file},
                 m.name, el("span", {class: "note", text: note}));
    b.addEventListener("click", () => {
      if (dirty() && !confirm("Discard the unsaved edit of " + material.path + "?")) return;
      selectMaterial(m.path).catch(showError);
    });
    list.append(el("li", {}, b));
  }
  const want = new URLSearchParams(location.search).get("prim");
  const first = data.materials.find((m) => m.path === want) ||
                data.materials.find((m) => !m.problem) || data.materials[0];
  if (first) await selectMaterial(first.path);
}

async function selectMaterial(prim, model) {
  const q = `prim=${encodeURIComponent(prim)}` + (model ? `&model=${encodeURIComponent(model)}` : "");
  for (const b of document.querySelectorAll("#materials button"))
    b.setAttribute("aria-current", String(b.dataset.prim === prim));
  let data;
  try {
    data = await api(`/api/material?${q}`);
  } catch (err) {
    if (!model) { material = null; $("main").hidden = true; }
    throw err;
  }
  showError(data.problem);
  material = data;
  $("main").hidden = false;
  $("material-title").textContent = data.path;
  const sel = $("model");
  sel.replaceChildren(...data.models.map((m) => el("option", {value: m, text: m})));
  sel.value = data.model;
  const err = data.fit.error == null ? "?" : sig(data.fit.error);
  $("fit-info").textContent = `${data.fit.metric} fit error ${err} · ${data.file}`;
  $("img-measured").removeAttribute("src");
  buildControls();
  buildChoice();
  history = {states: [], pos: -1};
  setState(clone(data.stored));
}

// -- history (undo / redo) --------------------------------------------------------------------

// Record the current state as one step (a slider released, a value entered, a choice made).
function commit() {
  if (!state) return;
  const top = history.states[history.pos];
  if (top !== undefined && JSON.stringify(top) === JSON.stringify(state)) { syncHistory(); return; }
  history.states = history.states.slice(0, history.pos + 1);
  history.states.push(clone(state));
  history.pos = history.states.length - 1;
  syncHistory();
}

function undo() {
  if (!state) return;
  commit(); // a change not yet committed (a slider still held) is a step of its own
  if (history.pos <= 0) return;
  history.pos -= 1;
  restore();
}

function redo() {
  if (!state || history.pos >= history.states.length - 1) return;
  history.pos += 1;
  restore();
}

function restore() {
  state = clone(history.states[history.pos]);
  showError(null);
  syncControls();
  schedule();
}

function syncHistory() {
  $("undo").disabled = history.pos <= 0;
  $("redo").disabled = history.pos >= history.states.length - 1;
  document.body.dataset.history = `${history.pos}/${history.states.length}`;
}

// -- controls ---------------------------------------------------------------------------------

function slider(id, label, min, max, step, onInput, extra) {
  const input = el("input", {type: "range", id, min, max, step});
  const out = el("output", {for: id, id: `${id}-out`});
  input.addEventListener("input", (e) => { lastInput = lastInput ?? e.timeStamp; onInput(+input.value); });
  input.addEventListener("change", commit); // released: one step however long the drag
  return el("div", {class: "row"}, el("label", {for: id, text: label}), input, out, extra);
}

function logPos(p, v) { const [lo, hi] = p.bounds; return LOG_STEPS * Math.log(v / lo) / Math.log(hi / lo); }
function logValue(p, pos) { const [lo, hi] = p.bounds; return lo * Math.pow(hi / lo, pos / LOG_STEPS); }
// an offset's track position in [-TRACK, TRACK] and back (0 <-> 0, ends <-> the range's ends)
function offsetPos([lo, hi], v) { return v >= 0 ? (hi > 0 ? TRACK * v / hi : 0) : (lo < 0 ? -TRACK * v / lo : 0); }
function offsetValue([lo, hi], pos) { return pos >= 0 ? hi * pos / TRACK : -lo * pos / TRACK; }
function showOffset(key, v) { return key === "hue" ? `${Math.round(v)}°` : signed(v, 3); }

function buildControls() {
  const box = $("params");
  box.replaceChildren();
  for (const p of material.parameters) {
    const fs = el("fieldset", {class: "param", id: `param-${p.name}`},
                  el("legend", {text: `${p.name} (${p.kind}, ${p.space})`}),
                  el("p", {class: "doc", text: p.doc}));
    if (p.control === "hsl") {
      fs.append(el("div", {class: "row"}, el("span", {text: "fit"}),
                   el("span", {class: "swatch", id: `sw-fit-${p.name}`, role: "img",
                               "aria-label": `${p.name} fitted colour`}),
                   el("span", {text: "edited"}),
                   el("span", {class: "swatch", id: `sw-${p.name}`, role: "img",
                               "aria-label": `${p.name} edited colour`})));
      fs.append(slider(`hue-${p.name}`, "hue (°)", -180, 180, 1,
                       (v) => { state.hue[p.name] = v; changed(); }));
      for (const key of ["saturation", "lightness"]) {
        const range = p.ranges[key];
        const row = slider(`${key}-${p.name}`, key, -TRACK, TRACK, 1,
                           (v) => { state[key][p.name] = offsetValue(range, v); changed(); });
        row.querySelector("input").setAttribute("title", `offset ${signed(range[0], 3)} … ${signed(range[1], 3)} (0 at the centre)`);
        fs.append(row);
      }
    } else if (p.control === "rgb") {
      ["r", "g", "b"].forEach((c, i) => {
        fs.append(slider(`${p.name}-${c}`, c, p.bounds[0], p.bounds[1], "any",
                         (v) => { state.set[p.name][i] = v; changed(); }));
      });
    } else {
      const log = p.control === "log";
      const num = el("input", {type: "number", id: `num-${p.name}`, min: p.bounds[0],
                               max: p.bounds[1], step: "any", "aria-label": `${p.name} value`});
      num.addEventListener("change", (e) => {
        const v = +num.value;
        if (num.value !== "" && v >= p.bounds[0] && v <= p.bounds[1]) {
          lastInput = e.timeStamp;
          state.set[p.name] = v; changed(); commit();
        } else showError(`${p.name}: ${num.value} is outside its bounds [${p.bounds}]`);
      });
      fs.append(slider(`p-${p.name}`, log ? `${p.name} (log)` : p.name,
                       log ? 0 : p.bounds[0], log ? LOG_STEPS : p.bounds[1], log ? 1 : "any",
                       (v) => { state.set[p.name] = log ? logValue(p, v) : v; changed(); }, num));
    }
    box.append(fs);
  }
}

// the library toggle (only with a library, not on an interpolated material), the stored
// choice, and the t sliders of an interpolated material
function buildChoice() {
  const interp = material.interpolation;
  $("library-box").hidden = !material.library || Boolean(interp);
  $("library-path").textContent = material.library || "";
  buildChoiceRows();
  $("choice-row").hidden = true;
  $("applies-to").hidden = true;
  const box = $("t-sliders");
  box.replaceChildren();
  $("interp-box").hidden = !interp;
  $("params").querySelectorAll("fieldset").forEach((f) => { f.disabled = Boolean(interp && interp.t); });
  if (!interp) return;
  $("interp-sources").textContent = interp.problem ? interp.problem :
    `A = ${interp.sources[0]}, B = ${interp.sources[1]}; the parameters below follow the t sliders`;
  if (!interp.t) return;
  const ts = Object.values(interp.t);
  $("t-link").checked = ts.every((v) => Math.abs(v - ts[0]) < 1e-6);
  for (const p of material.parameters) {
    box.append(slider(`t-${p.name}`, `t ${p.name}`, 0, 1, 0.01, (v) => {
      if ($("t-link").checked) for (const q of material.parameters) state.t[q.name] = v;
      else state.t[p.name] = v;
      changed();
    }));
  }
}

// "publish applies this edit to: A 0.6, B 0.4" from an applies_to reply (or a stored choice)
function describeApplies(a, own) {
  const parts = [];
  if (a.original_weight > 0) parts.push(`${own} ${a.original_weight.toFixed(2)}`);
  for (const m of a.materials) parts.push(`${m.name} ${m.weight.toFixed(2)}`);
  return parts.join(", ");
}

function showApplies(r) {
  const a = r.applies_to;
  const line = $("applies-to");
  if (!a) { line.hidden = true; $("choice-row").hidden = true; return; }
  const own = a.kind === "interpolation" ? a.sources[0] : "this material";
  if (a.kind === "library") {
    $("choice-row").hidden = false;
    $("choice").textContent = a.materials.length ? `Save stores: ${describeApplies(a, "the original")}`
      : "the original is nearest (Save stores no library material)";
  }
  const moved = a.original_weight < 1 - 1e-9;
  line.hidden = !moved;
  line.textContent = moved ? `The previews show the edit of this material's own measurement; ` +
    `publish applies this edit to (and the verdict judges): ${describeApplies(a, own)}` : "";
  if (a.kind === "interpolation" && r.edited) {
    $("interp-params").textContent = "interpolated: " + Object.entries(r.edited).map(([k, v]) =>
      `${k} ${Array.isArray(v) ? v.map((x) => sig(x)).join(", ") : sig(v)}`).join(" · ");
  }
}

function syncControls() {
  if (state.t) {
    for (const p of material.parameters) {
      $(`t-${p.name}`).value = state.t[p.name];
      $(`t-${p.name}-out`).textContent = (+state.t[p.name]).toFixed(2);
    }
  }
  if (state.library !== undefined) $("library").checked = state.library;
  for (const p of material.parameters) {
    if (p.control === "hsl") {
      for (const key of ["hue", "saturation", "lightness"]) {
        const v = state[key][p.name] || 0;
        $(`${key}-${p.name}`).value = key === "hue" ? v : offsetPos(p.ranges[key], v);
        $(`${key}-${p.name}-out`).textContent = showOffset(key, v);
      }
      $(`sw-fit-${p.name}`).style.background = p.fit_hex;
    } else if (p.control === "rgb") {
      ["r", "g", "b"].forEach((c, i) => {
        $(`${p.name}-${c}`).value = state.set[p.name][i];
        $(`${p.name}-${c}-out`).textContent = sig(state.set[p.name][i]);
      });
    } else {
      const v = state.set[p.name];
      $(`p-${p.name}`).value = p.control === "log" ? logPos(p, v) : v;
      $(`p-${p.name}-out`).textContent = "";
      if (document.activeElement !== $(`num-${p.name}`)) $(`num-${p.name}`).value = sig(v);
    }
  }
  $("transfer").value = state.transfer || "auto";
  const auto = state.blend === "auto";
  $("blend-auto").checked = auto;
  $("blend").disabled = auto;
  if (!auto) { $("blend").value = state.blend; $("blend-out").textContent = (+state.blend).toFixed(2); }
  const unsaved = dirty();
  $("save").disabled = !unsaved;
  $("revert").disabled = !unsaved;
  $("save-state").textContent = unsaved ? "unsaved changes" : (material.has_edit ? "stored edit" : "no edit stored");
  syncHistory();
}

function dirty() {
  return Boolean(material && state) && JSON.stringify(state) !== JSON.stringify(material.stored);
}

// a new state from outside the history (a material opened, revert, reset): one step
function setState(s) { state = s; commit(); syncControls(); schedule(); }
function changed() { showError(null); syncControls(); schedule(); }

// -- preview ----------------------------------------------------------------------------------

// Ask for a preview now (requests do not pile up: while one is in flight the latest state
// follows it), then the verdict and slice once the sliders rest.
function schedule() {
  document.body.dataset.preview = "pending";
  cancelCheck();
  preview();
}

function cancelCheck() {
  clearTimeout(checkTimer);
  checkTimer = null;
  if (checkAbort) { checkAbort.abort(); checkAbort = null; }
}

async function preview() {
  if (inFlight) { again = true; return; }
  inFlight = true;
  again = false;
  const asked = clone(state);
  const t0 = lastInput;
  lastInput = null;
  $("preview-state").textContent = "rendering…";
  $("verdict").className = "";
  $("verdict").textContent = "checking…";
  try {
    const r = await api("/api/preview", {...asked, verdict: false, residual: $("residual").value,
                                         ...(SIZE ? {size: SIZE} : {})});
    if (!material || asked.prim !== material.path) return;
    const loads = [];
    for (const k of ["edited", "analytic", "measured", "residual"]) {
      const img = $(`img-${k}`);
      if (r.images[k] && img.src !== r.images[k]) {
        img.src = r.images[k];
        img.width = img.height = r.size;
        if (k === "edited") loads.push(img.decode().catch(() => null));
      }
    }
    await Promise.all(loads);
    if (t0 !== null) {
      window.editorLatency.push(performance.now() - t0);
      if (window.editorLatency.length > 10000) window.editorLatency.shift();
    }
    for (const [name, sw] of Object.entries(r.swatches)) {
      const s = document.getElementById(`sw-${name}`);
      if (s) s.style.background = sw.edited;
    }
    $("residual-max").textContent = r.residual_max == null ? "" : `0 … ${sig(r.residual_max)} 1/sr`;
    showBlend(r);
    showApplies(r);
    $("preview-state").textContent = r.render_error ? `preview failed: ${r.render_error}`
      : `preview ${r.size}px in ${(1000 * r.seconds).toFixed(0)} ms`;
    seq += 1;
    document.body.dataset.previewSeq = String(seq);
  } catch (err) {
    showError(err);
    $("preview-state").textContent = "preview failed";
  } finally {
    inFlight = false;
    if (again) preview();
    else {
      clearTimeout(checkTimer);
      checkTimer = setTimeout(check, CHECK_IDLE_MS);
    }
  }
}

// The verdict of the edited table (exactly as `usdbrdf edit` judges it) and the BRDF slice:
// one request once the sliders rest, dropped (here and on the server) when a newer state comes.
async function check() {
  checkTimer = null;
  const asked = clone(state);
  const ctl = new AbortController();
  checkAbort = ctl;
  try {
    const r = await api("/api/check", asked, ctl.signal);
    if (ctl.signal.aborted || r.superseded || !material || asked.prim !== material.path) return;
    showVerdict(r.plausibility);
    showBlend(r);
    showApplies(r);
    drawSlice(r.slice);
    checkSeq += 1;
    document.body.dataset.checkSeq = String(checkSeq);
    document.body.dataset.preview = "fresh";
  } catch (err) {
    if (ctl.signal.aborted) return;
    showError(err);
    $("verdict").textContent = "check failed";
    document.body.dataset.preview = "fresh";
  } finally {
    if (checkAbort === ctl) checkAbort = null;
  }
}

// the share of the residual the transfer changes (null from a preview while dragging: the
// check brings it) and the blend used
function showBlend(r) {
  $("clamped").textContent = r.clamped_fraction == null ? "…" : `${(100 * r.clamped_fraction).toFixed(2)} %`;
  $("blend-used").textContent = r.blend.toFixed(3) + (r.blend_mode === "auto" ? " (auto)" : "");
  if (state.blend === "auto") { $("blend").value = r.blend; $("blend-out").textContent = r.blend.toFixed(2); }
}

function showVerdict(p) {
  // the verdict is the edited table's own (as validate and publish judge it); the model's
  // albedo at the edited parameters is shown for information
  const pe = p.edited, pm = p.model;
  const problems = pe.messages.map((m) => `edited measurement: ${m}`);
  const rec = pe.reciprocity_error === null ? "" :
    ` · reciprocity ${sig(pe.reciprocity_error)} (limit ${sig(pe.reciprocity_tolerance)})`;
  const v = $("verdict");
  v.className = p.ok ? "ok" : "bad";
  v.textContent = (p.ok ? "plausible" : "NOT plausible") +
    ` · max albedo ${pe.max_albedo.map((x) => sig(x, 4)).join(", ")} (edited measurement, limit ` +
    `${pe.albedo_tolerance})${rec} · model ${pm.max_albedo.map((x) => sig(x, 4)).join(", ")}` +
    (p.ok ? "" : ` · ${problems[0]}` + (problems.length > 1 ? ` (+${problems.length - 1} more)` : ""));
  v.title = problems.join("\n");
}

// -- the BRDF slice (incident plane, log scale) ------------------------------------------------

const CURVES = [["measured", "measured", "#9aa0a6"], ["fit", "fit", "#6fb3ff"],
                ["edited_fit", "edited fit", "#d2a8ff"], ["edited", "edited table", "#ffa657"]];
const LUM = [0.2126, 0.7152, 0.0722];

function drawSlice(s) {
  const W = 360, H = 220, L = 44, R = 8, T = 8, B = 28;
  const plot = $("slice");
  plot.replaceChildren();
  const lum = (rgb) => Math.max(1e-4, rgb[0] * LUM[0] + rgb[1] * LUM[1] + rgb[2] * LUM[2]);
  const series = CURVES.map(([k]) => s[k].map(lum));
  const all = series.flat();
  const lo = Math.floor(Math.log10(Math.min(...all))), hi = Math.ceil(Math.log10(Math.max(...all)));
  const x = (t) => L + (t + 90) / 180 * (W - L - R);
  const y = (v) => T + (hi - Math.log10(v)) / Math.max(1, hi - lo) * (H - T - B);
  plot.setAttribute("viewBox", `0 0 ${W} ${H}`);
  for (let d = lo; d <= hi; d++) {
    plot.append(svg("line", {x1: L, x2: W - R, y1: y(10 ** d), y2: y(10 ** d), stroke: "#3a3e44"}));
    const t = svg("text", {x: L - 4, y: y(10 ** d) + 4, "text-anchor": "end", fill: "#9aa0a6", "font-size": 10});
    t.textContent = `1e${d}`;
    plot.append(t);
  }
  for (const t of [-90, -45, 0, 45, 90]) {
    const lab = svg("text", {x: x(t), y: H - B + 14, "text-anchor": "middle", fill: "#9aa0a6", "font-size": 10});
    lab.textContent = `${t}°`;
    plot.append(lab);
  }
  const cap = svg("text", {x: (L + W) / 2, y: H - 2, "text-anchor": "middle", fill: "#9aa0a6", "font-size": 10});
  cap.textContent = `θo (θi = ${Math.round(s.theta_i)}°, incident plane; luminance, ${s.unit})`;
  plot.append(cap);
  CURVES.forEach(([k, , colour], i) => {
    const pts = series[i].map((v, j) => `${x(s.theta_o[j]).toFixed(1)},${y(v).toFixed(1)}`).join(" ");
    plot.append(svg("polyline", {points: pts, fill: "none", stroke: colour, "stroke-width": 1.5,
                                 "data-curve": k}));
  });
  $("slice-legend").replaceChildren(...CURVES.map(([, label, colour]) =>
    el("span", {class: "legend"}, (() => { const sw = el("span", {class: "key"}); sw.style.background = colour; return sw; })(), label)));
}

// -- buttons ----------------------------------------------------------------------------------

async function save() {
  $("save").disabled = true;
  $("save-state").textContent = "saving…";
  try {
    const r = await api("/api/save", state);
    material.stored = r.stored;
    material.has_edit = true;
    material.choice = r.choice;
    buildChoiceRows();
    state = clone(r.stored);
    commit(); // the history stays: a save is no step back or forth
    syncControls();
    $("save-state").textContent = `saved to ${r.edits_layer}`;
    document.body.dataset.saved = String(+(document.body.dataset.saved || 0) + 1);
    loadMaterialsNotes();
  } catch (err) {
    showError(err);
    syncControls();
  }
}

async function publish() {
  if (dirty() && !confirm("Publish what the stage holds (the unsaved edit is not published)?")) return;
  const button = $("publish");
  button.disabled = true;
  document.body.dataset.publish = "busy";
  const out = $("publish-report");
  out.hidden = false;
  out.className = "busy";
  out.replaceChildren(el("p", {text: "publishing… (previews and edits go on meanwhile)"}));
  try {
    const r = await api("/api/publish", {});
    showPublish(r);
    document.body.dataset.publish = r.ok ? "ok" : "failed";
  } catch (err) {
    showPublish({ok: false, error: String(err.message || err), report: null});
    document.body.dataset.publish = "failed";
  } finally {
    button.disabled = false;
    document.body.dataset.published = String(+(document.body.dataset.published || 0) + 1);
  }
}

function showPublish(r) {
  const out = $("publish-report");
  out.className = r.ok ? "ok" : "bad";
  const head = el("p", {text: r.ok ? `published in ${(r.seconds || 0).toFixed(1)} s` : "publish FAILED"});
  const parts = [head];
  if (r.error) {
    // the gate names each material whose edit fails it: every message, one a line
    const [first, ...rest] = r.error.split(": publish stopped before writing anything: ");
    const msgs = rest.length ? rest.join("").split("; ") : [first];
    if (rest.length) parts.push(el("p", {text: `${first}: publish stopped before writing anything:`}));
    parts.push(el("ul", {id: "publish-errors"}, ...msgs.map((m) => el("li", {class: "bad", text: m}))));
  }
  const rep = r.report;
  if (rep) {
    parts.push(el("p", {class: "muted", text: `into ${rep.out}`}));
    parts.push(el("ul", {id: "publish-materials"}, ...(rep.materials || []).map((m) =>
      el("li", {text: `${m.material || m.name || "?"}: ${m.model || ""}${m.edited ? ", edited" : ""}` +
                      (m.file ? ` → ${m.file}` : "") + (m.reused ? " (reused)" : "")}))));
    for (const u of rep.unresolved || []) parts.push(el("p", {class: "bad", text: `unresolved: ${u}`}));
    const det = el("details", {}, el("summary", {text: "full report"}),
                   el("pre", {text: JSON.stringify(rep, null, 2)}));
    parts.push(det);
  }
  out.replaceChildren(...parts);
}

async function loadMaterialsNotes() {
  const data = await api("/api/materials");
  for (const m of data.materials) {
    const b = document.querySelector(`#materials button[data-prim="${CSS.escape(m.path)}"] .note`);
    if (b && m.edited) b.textContent = `edited (${m.edit_model})`;
  }
}

function buildChoiceRows() {
  // the stored edit's library choice (read back through ops.edit_choice)
  const sc = material.choice;
  $("stored-choice-row").hidden = !sc;
  if (sc) {
    $("stored-choice").textContent = sc.problem ? `through a library: ${sc.problem}` :
      `through ${sc.library}: ${describeApplies(sc, "this material")}` +
      (material.library ? "" : " (this editor has no library: Save stores the edit without one)");
  }
}

function resetToFit() {
  const s = {prim: material.path, model: material.model, set: {}, hue: {}, saturation: {},
             lightness: {}, blend: 0, transfer: state.transfer || "auto"};
  if (state.library !== undefined) s.library = state.library;
  if (state.t) s.t = Object.fromEntries(material.parameters.map((p) => [p.name, 0])); // = A
  for (const p of material.parameters) {
    if (p.control === "hsl") for (const k of ["hue", "saturation", "lightness"]) s[k][p.name] = 0;
    else s.set[p.name] = clone(p.fit);
  }
  setState(s);
}

function onKey(e) {
  if (!(e.ctrlKey || e.metaKey) || e.altKey) return;
  const t = e.target;
  if (t && (t.tagName === "TEXTAREA" || (t.tagName === "INPUT" && t.type !== "range" && t.type !== "checkbox"))) return; // the field's own undo
  const k = e.key.toLowerCase();
  if (k === "z" && !e.shiftKey) { e.preventDefault(); undo(); }
  else if ((k === "z" && e.shiftKey) || k === "y") { e.preventDefault(); redo(); }
}

function init() {
  $("model").addEventListener("change", (e) => {
    if (dirty() && !confirm("Discard the unsaved edit of " + material.path + "?")) {
      e.target.value = material.model;
      return;
    }
    selectMaterial(material.path, e.target.value).catch(showError);
  });
  window.addEventListener("beforeunload", (e) => { if (dirty()) e.preventDefault(); });
  $("blend").addEventListener("input", (e) => { lastInput = lastInput ?? e.timeStamp; state.blend = +e.target.value; changed(); });
  $("blend").addEventListener("change", commit);
  $("transfer").addEventListener("change", (e) => { state.transfer = e.target.value; changed(); commit(); });
  $("library").addEventListener("change", (e) => { state.library = e.target.checked; changed(); commit(); });
  $("blend-auto").addEventListener("change", (e) => {
    state.blend = e.target.checked ? "auto" : +$("blend").value; changed(); commit();
  });
  $("save").addEventListener("click", save);
  $("undo").addEventListener("click", undo);
  $("redo").addEventListener("click", redo);
  $("publish").addEventListener("click", publish);
  $("residual").addEventListener("change", () => { if (state) schedule(); }); // a view, no step
  document.addEventListener("keydown", onKey);
  $("revert").addEventListener("click", () => setState(clone(material.stored)));
  $("reset").addEventListener("click", resetToFit);
  $("quit").addEventListener("click", async () => {
    await api("/api/quit", {}).catch(showError);
    document.body.replaceChildren(el("p", {text: "The editor has stopped; close this tab."}));
  });
  loadMaterials().catch(showError);
}

document.addEventListener("DOMContentLoaded", init);
