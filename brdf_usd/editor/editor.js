// usdbrdf editor: the page over the JSON API of brdf_usd/editor/http.py (no dependencies).
// State = what `usdbrdf edit` takes: {prim, model, set, hue, saturation, lightness, blend,
// transfer}.
"use strict";

const $ = (id) => document.getElementById(id);
const LOG_STEPS = 1000;
let material = null; // GET /api/material reply
let state = null; // the state being edited
let timer = null;
let inFlight = false;
let again = false;
let seq = 0;

function clone(x) { return JSON.parse(JSON.stringify(x)); }
function fmt(v) { return Math.abs(v) >= 1000 || (v !== 0 && Math.abs(v) < 0.001) ? v.toExponential(3) : (+v.toFixed(4)).toString(); }
function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "text") e.textContent = v; else e.setAttribute(k, v);
  }
  for (const c of children) if (c) e.append(c);
  return e;
}

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)};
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
  const err = data.fit.error == null ? "?" : fmt(data.fit.error);
  $("fit-info").textContent = `${data.fit.metric} fit error ${err} · ${data.file}`;
  $("img-measured").removeAttribute("src");
  buildControls();
  setState(clone(data.stored));
}

// -- controls ---------------------------------------------------------------------------------

function slider(id, label, min, max, step, onInput, extra) {
  const input = el("input", {type: "range", id, min, max, step});
  const out = el("output", {for: id, id: `${id}-out`});
  input.addEventListener("input", () => onInput(+input.value));
  return el("div", {class: "row"}, el("label", {for: id, text: label}), input, out, extra);
}

function logPos(p, v) { const [lo, hi] = p.bounds; return LOG_STEPS * Math.log(v / lo) / Math.log(hi / lo); }
function logValue(p, pos) { const [lo, hi] = p.bounds; return lo * Math.pow(hi / lo, pos / LOG_STEPS); }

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
      const steps = {hue: 1, saturation: 0.001, lightness: 0.001};
      for (const key of ["hue", "saturation", "lightness"]) {
        const [lo, hi] = p.ranges[key];
        fs.append(slider(`${key}-${p.name}`, key === "hue" ? "hue (°)" : key, lo, hi, steps[key],
                         (v) => { state[key][p.name] = v; changed(); }));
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
      num.addEventListener("change", () => {
        const v = +num.value;
        if (v >= p.bounds[0] && v <= p.bounds[1]) { state.set[p.name] = v; changed(); }
        else showError(`${p.name}: ${num.value} is outside its bounds [${p.bounds}]`);
      });
      fs.append(slider(`p-${p.name}`, log ? `${p.name} (log)` : p.name,
                       log ? 0 : p.bounds[0], log ? LOG_STEPS : p.bounds[1], log ? 1 : "any",
                       (v) => { state.set[p.name] = log ? logValue(p, v) : v; changed(); }, num));
    }
    box.append(fs);
  }
}

function syncControls() {
  for (const p of material.parameters) {
    if (p.control === "hsl") {
      for (const key of ["hue", "saturation", "lightness"]) {
        const v = state[key][p.name] || 0;
        $(`${key}-${p.name}`).value = v;
        $(`${key}-${p.name}-out`).textContent = key === "hue" ? `${Math.round(v)}°` : fmt(v);
      }
      $(`sw-fit-${p.name}`).style.background = p.fit_hex;
    } else if (p.control === "rgb") {
      ["r", "g", "b"].forEach((c, i) => {
        $(`${p.name}-${c}`).value = state.set[p.name][i];
        $(`${p.name}-${c}-out`).textContent = fmt(state.set[p.name][i]);
      });
    } else {
      const v = state.set[p.name];
      $(`p-${p.name}`).value = p.control === "log" ? logPos(p, v) : v;
      $(`p-${p.name}-out`).textContent = "";
      if (document.activeElement !== $(`num-${p.name}`)) $(`num-${p.name}`).value = fmt(v);
    }
  }
  $("transfer").value = state.transfer || "auto";
  const auto = state.blend === "auto";
  $("blend-auto").checked = auto;
  $("blend").disabled = auto;
  if (!auto) { $("blend").value = state.blend; $("blend-out").textContent = fmt(+state.blend); }
  const unsaved = dirty();
  $("save").disabled = !unsaved;
  $("revert").disabled = !unsaved;
  $("save-state").textContent = unsaved ? "unsaved changes" : (material.has_edit ? "stored edit" : "no edit stored");
}

function dirty() {
  return Boolean(material && state) && JSON.stringify(state) !== JSON.stringify(material.stored);
}

function setState(s) { state = s; syncControls(); schedule(0); }
function changed() { showError(null); syncControls(); schedule(120); }

// -- preview ----------------------------------------------------------------------------------

function schedule(ms) {
  document.body.dataset.preview = "pending";
  clearTimeout(timer);
  timer = setTimeout(preview, ms);
}

async function preview() {
  if (inFlight) { again = true; return; }
  inFlight = true;
  again = false;
  const asked = clone(state);
  $("preview-state").textContent = "rendering…";
  try {
    const r = await api("/api/preview", asked);
    if (!material || asked.prim !== material.path) return;
    for (const k of ["edited", "analytic", "measured"]) {
      const img = $(`img-${k}`);
      if (r.images[k]) { img.src = r.images[k]; img.width = img.height = r.size; }
    }
    for (const [name, sw] of Object.entries(r.swatches)) {
      const s = document.getElementById(`sw-${name}`);
      if (s) s.style.background = sw.edited;
    }
    $("clamped").textContent = `${(100 * r.clamped_fraction).toFixed(2)} %`;
    $("blend-used").textContent = fmt(r.blend) + (r.blend_mode === "auto" ? " (auto)" : "");
    if (state.blend === "auto") { $("blend").value = r.blend; $("blend-out").textContent = fmt(r.blend); }
    // the verdict is the edited table's own (as validate and publish judge it); the model's
    // albedo at the edited parameters is shown for information
    const pe = r.plausibility.edited, pm = r.plausibility.model;
    const problems = pe.messages.map((m) => `edited measurement: ${m}`);
    const rec = pe.reciprocity_error === null ? "" :
      ` · reciprocity ${fmt(pe.reciprocity_error)} (limit ${fmt(pe.reciprocity_tolerance)})`;
    const v = $("verdict");
    v.className = r.plausibility.ok ? "ok" : "bad";
    v.textContent = (r.plausibility.ok ? "plausible" : "NOT plausible") +
      ` · max albedo ${pe.max_albedo.map(fmt).join(", ")} (edited measurement, limit ` +
      `${pe.albedo_tolerance})${rec} · model ${pm.max_albedo.map(fmt).join(", ")}` +
      (r.plausibility.ok ? "" : ` · ${problems[0]}` + (problems.length > 1 ? ` (+${problems.length - 1} more)` : ""));
    v.title = problems.join("\n");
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
    else document.body.dataset.preview = "fresh";
  }
}

// -- buttons ----------------------------------------------------------------------------------

async function save() {
  $("save").disabled = true;
  $("save-state").textContent = "saving…";
  try {
    const r = await api("/api/save", state);
    material.stored = r.stored;
    material.has_edit = true;
    state = clone(r.stored);
    syncControls();
    $("save-state").textContent = `saved to ${r.edits_layer}`;
    document.body.dataset.saved = String(+(document.body.dataset.saved || 0) + 1);
    loadMaterialsNotes();
  } catch (err) {
    showError(err);
    syncControls();
  }
}

async function loadMaterialsNotes() {
  const data = await api("/api/materials");
  for (const m of data.materials) {
    const b = document.querySelector(`#materials button[data-prim="${CSS.escape(m.path)}"] .note`);
    if (b && m.edited) b.textContent = `edited (${m.edit_model})`;
  }
}

function resetToFit() {
  const s = {prim: material.path, model: material.model, set: {}, hue: {}, saturation: {},
             lightness: {}, blend: 0, transfer: state.transfer || "auto"};
  for (const p of material.parameters) {
    if (p.control === "hsl") for (const k of ["hue", "saturation", "lightness"]) s[k][p.name] = 0;
    else s.set[p.name] = clone(p.fit);
  }
  setState(s);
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
  $("blend").addEventListener("input", (e) => { state.blend = +e.target.value; changed(); });
  $("transfer").addEventListener("change", (e) => { state.transfer = e.target.value; changed(); });
  $("blend-auto").addEventListener("change", (e) => {
    state.blend = e.target.checked ? "auto" : +$("blend").value; changed();
  });
  $("save").addEventListener("click", save);
  $("revert").addEventListener("click", () => setState(clone(material.stored)));
  $("reset").addEventListener("click", resetToFit);
  $("quit").addEventListener("click", async () => {
    await api("/api/quit", {}).catch(showError);
    document.body.replaceChildren(el("p", {text: "The editor has stopped; close this tab."}));
  });
  loadMaterials().catch(showError);
}

document.addEventListener("DOMContentLoaded", init);
