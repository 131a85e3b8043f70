// The wetgrip lab dashboard: plain JavaScript over the service's own API.
// Every figure shown comes from the server (statusInfo, results, SVG plots);
// API errors are shown as their problem+json detail.
"use strict";

const main = document.getElementById("main");
const errorBox = document.getElementById("error");
const streams = new Map();
// Each navigation gets a number; a page still loading when the person moves
// on must not draw over the newer one.
let generation = 0;

function show(mine, ...nodes) {
  if (mine !== generation) return false;
  main.replaceChildren(...nodes);
  return true;
}
const TERMINAL = ["successful", "failed", "dismissed"];

function showError(message) {
  errorBox.textContent = message;
  errorBox.hidden = false;
}

function clearError() {
  errorBox.hidden = true;
  errorBox.textContent = "";
}

// The server wants an API key this page has not given (or one it revoked).
class KeyNeeded extends Error {}

async function api(path, options = {}) {
  const response = await fetch(path, { headers: { accept: "application/json" }, ...options });
  const type = response.headers.get("content-type") || "";
  if (!response.ok) {
    let detail = `${response.status} ${response.statusText}`;
    if (type.includes("json")) {
      const problem = await response.json();
      detail = problem.field ? `${problem.title}: ${problem.detail} (field ${problem.field})` : `${problem.title}: ${problem.detail}`;
    }
    if (response.status === 401) throw new KeyNeeded(detail);
    throw new Error(detail);
  }
  if (response.status === 204) return null;
  return type.includes("json") ? response.json() : response.text();
}

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v;
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (v !== undefined && v !== null) node.setAttribute(k, v);
  }
  for (const c of children) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return node;
}

function closeStreams() {
  for (const s of streams.values()) s.close();
  streams.clear();
}

// One EventSource per live job; `onStatus` gets every statusInfo.
function follow(mine, jobId, onStatus) {
  if (mine !== generation || streams.has(jobId)) return;
  const source = new EventSource(`/jobs/${jobId}/events`);
  source.addEventListener("status", (e) => {
    const info = JSON.parse(e.data);
    onStatus(info);
    if (TERMINAL.includes(info.status)) {
      source.close();
      streams.delete(jobId);
    }
  });
  source.onerror = () => {
    // The server ends the stream at a terminal status; a browser would
    // reconnect with Last-Event-ID, which the server honours.
  };
  streams.set(jobId, source);
}

function statusCell(info) {
  return el("span", { class: `status-${info.status}`, "data-status": info.status }, info.status);
}

function progressBar(info) {
  return el("progress", { max: "100", value: String(info.progress ?? 0), "aria-label": `progress ${info.progress ?? 0} %` });
}

async function jobsPage(mine, params) {
  const filter = params.get("status") || "";
  const list = await api(`/jobs?limit=100${filter ? `&status=${filter}` : ""}`);
  const select = el("select", { id: "status-filter", "aria-label": "filter by status", onchange: (e) => { location.hash = e.target.value ? `#/jobs?status=${e.target.value}` : "#/jobs"; } },
    ...["", "accepted", "running", "successful", "failed", "dismissed"].map((s) => {
      const o = el("option", { value: s }, s || "all statuses");
      if (s === filter) o.selected = true;
      return o;
    }));
  const body = el("tbody");
  for (const info of list.jobs) {
    const row = el("tr", { "data-job": info.jobID },
      el("td", {}, el("a", { href: `#/jobs/${info.jobID}` }, info.jobID.slice(0, 8))),
      el("td", { class: "status" }, statusCell(info)),
      el("td", { class: "progress" }, progressBar(info), ` ${info.progress} %`),
      el("td", { class: "message" }, info.message || ""),
      el("td", {}, info.created));
    body.append(row);
    if (!TERMINAL.includes(info.status)) {
      follow(mine, info.jobID, (live) => {
        row.querySelector(".status").replaceChildren(statusCell(live));
        row.querySelector(".progress").replaceChildren(progressBar(live), ` ${live.progress} %`);
        row.querySelector(".message").textContent = live.message || "";
      });
    }
  }
  show(mine, 
    el("h2", {}, "Jobs"),
    el("p", {}, select, " ", el("a", { href: "#/new" }, "Submit a job")),
    el("table", { id: "jobs" }, el("thead", {}, el("tr", {}, ...["job", "status", "progress", "message", "created"].map((h) => el("th", {}, h)))), body),
  );
}

function plot(src, caption) {
  return el("figure", {}, el("img", { src, alt: caption, loading: "lazy" }), el("figcaption", {}, caption));
}

async function jobPage(mine, id) {
  const info = await api(`/jobs/${id}`);
  const status = el("dl", { id: "job-status" });
  const plots = el("div", { class: "plots", id: "plots" });
  const downloads = el("p", { id: "downloads" });
  const render = async (s) => {
    status.replaceChildren(
      el("dt", {}, "status"), el("dd", {}, statusCell(s)),
      el("dt", {}, "progress"), el("dd", {}, progressBar(s), ` ${s.progress} %`),
      el("dt", {}, "message"), el("dd", {}, s.message || ""),
      el("dt", {}, "created"), el("dd", {}, s.created || ""),
      el("dt", {}, "started"), el("dd", {}, s.started || "-"),
      el("dt", {}, "finished"), el("dd", {}, s.finished || "-"),
      el("dt", {}, "attempts"), el("dd", {}, s.attempts ?? ""));
    if (s.status === "successful" && !plots.childElementCount) {
      const doc = await api(`/jobs/${id}/results`);
      const v = doc.results.length ? doc.results[Math.floor(doc.results.length / 2)].velocity_m_s : 1;
      const survey = (doc.segments || []).length > 0;
      tables.replaceChildren(resultsTable(doc), ...(survey ? [segmentsTable(doc)] : []));
      plots.replaceChildren(
        ...(survey ? [plot(`/jobs/${id}/plots/road.svg`, "grip along the road: mu per segment with its 95 % interval, MPD, the threshold")] : []),
        plot(`/jobs/${id}/plots/spread.svg`, "patch spread per velocity: mu of every patch, mean and 95 % interval"),
        plot(`/jobs/${id}/plots/friction.svg`, "equilibrium mu against velocity, with Persson"),
        plot(`/jobs/${id}/plots/convergence.svg`, "mu per report window (patch 0)"),
        plot(`/jobs/${id}/plots/penetration.svg`, "penetration depth and mean separation"),
        plot(`/jobs/${id}/plots/shape.svg?velocity=${v}`, `deformed rubber at ${v} m/s (patch 0)`));
      downloads.replaceChildren("Downloads: ", el("a", { href: `/jobs/${id}/results` }, "result document (JSON)"), " · ",
        el("a", { href: `/jobs/${id}/results.csv` }, "results (CSV)"), " · ",
        el("a", { href: `/jobs/${id}/patches.csv` }, "every patch (CSV)"), " · ",
        el("a", { href: `/jobs/${id}/results.geojson` }, "GeoJSON (needs the profile's alignment)"));
      inputs.replaceChildren(el("h3", {}, "Inputs"), el("pre", {}, JSON.stringify(doc.settings, null, 1)));
    }
  };
  const tables = el("section", { id: "results" });
  const inputs = el("section", { id: "inputs" });
  const dismiss = el("button", { class: "secondary", onclick: async () => {
    try { clearError(); await api(`/jobs/${id}`, { method: "DELETE" }); location.hash = "#/jobs"; } catch (e) { showError(e.message); }
  } }, TERMINAL.includes(info.status) ? "Delete job" : "Dismiss job");
  show(mine, el("h2", {}, `Job ${id}`), status, el("p", {}, dismiss), tables, downloads, plots, inputs);
  await render(info);
  if (!TERMINAL.includes(info.status)) follow(mine, id, (s) => render(s).catch((e) => showError(e.message)));
}

// A number with `digits` decimals, or a dash when absent.
function num(x, digits = 4) {
  return x === null || x === undefined || Number.isNaN(x) ? "-" : Number(x).toFixed(digits);
}

// A statistic as "mean [low, high]" (the 95 % interval of MODEL.md 7.1).
function withInterval(st, digits = 4) {
  if (!st) return "-";
  return st.ci95 ? `${num(st.mean, digits)} [${num(st.ci95[0], digits)}, ${num(st.ci95[1], digits)}]` : num(st.mean, digits);
}

function table(id, head, rows) {
  return el("table", { id },
    el("thead", {}, el("tr", {}, ...head.map((h) => el("th", {}, h)))),
    el("tbody", {}, ...rows.map((r) => el("tr", {}, ...r.map((c) => el("td", {}, c))))));
}

// The job's figures per velocity: what a user reads first.
function resultsTable(doc) {
  return table("results-table",
    ["v (m/s)", "patches", "mu [95 %]", "mu_work", "depth (mm)", "contact", "dT max (degC)", "Persson mu"],
    doc.results.map((r) => {
      const s = r.sampling || {};
      return [num(r.velocity_m_s, 2), String(s.mu ? s.mu.n : 1), s.mu ? withInterval(s.mu) : num(r.friction.mu),
        num(r.friction.mu_work), num(r.penetration.depth_mm), num(r.penetration.contact_ratio, 3),
        num(r.friction.temperature_rise_max_c, 1), num(r.persson_mu)];
    }));
}

// A survey's segments: chainage, MPD, mu per velocity, the flag.
function segmentsTable(doc) {
  const rows = [];
  for (const g of doc.segments) {
    if (g.error) { rows.push([String(g.index), `${num(g.start_chainage_m, 1)}-${num(g.end_chainage_m, 1)}`, "-", "-", `failed: ${g.error}`, ""]); continue; }
    for (const r of g.results) {
      const s = r.sampling;
      const flag = s.flagged_certain ? "below (certain)" : s.flagged ? "below" : "";
      rows.push([String(g.index), `${num(g.start_chainage_m, 1)}-${num(g.end_chainage_m, 1)}`, num(g.mpd_mm, 3), num(r.velocity_m_s, 2), withInterval(s.mu), flag]);
    }
  }
  return table("segments-table", ["segment", "chainage (m)", "MPD (mm)", "v (m/s)", "mu [95 %]", "flag"], rows);
}

function field(label, input) {
  return el("label", {}, label, input);
}

// The inputs shown first; every other input of the process description is
// under "All model settings". Titles, types and defaults come from the
// server (GET /processes/wet-grip), derived from the job inputs themselves.
const FIRST_INPUTS = ["velocities_m_s", "temperature_c", "pressure_mpa", "elements", "spacing_um", "slide_mm",
  "patches", "ci_target_rel", "segment_m", "start_chainage_m", "mu_threshold", "profile_offset_mm"];

// An input element for one described input, named after it.
function inputFor(name, schema) {
  const d = schema.default;
  if (schema.type === "boolean") {
    const box = el("input", { name, type: "checkbox" });
    box.checked = d === true;
    return box;
  }
  if (schema.oneOf) {
    const values = schema.oneOf.map((o) => o.enum[0]);
    const sel = el("select", { name }, ...values.map((v) => el("option", { value: v }, v)));
    sel.value = d;
    return sel;
  }
  if (schema.type === "array") return el("input", { name, value: (d || []).join(","), "data-kind": "list" });
  const attrs = { name, type: "number", step: schema.type === "integer" ? "1" : "any", "data-kind": schema.type };
  if (d !== null && d !== undefined) attrs.value = String(d);
  if (schema.nullable) attrs.placeholder = "default";
  return el("input", attrs);
}

// The value of one input element as the API takes it (undefined: leave it out).
function valueOf(input) {
  if (input.type === "checkbox") return input.checked;
  if (input.tagName === "SELECT") return input.value;
  const text = input.value.trim();
  if (input.dataset.kind === "list") return text.split(",").map((s) => Number(s.trim()));
  if (text === "") return undefined;
  return Number(text);
}

async function newJobPage(mine) {
  const [profiles, materials, process] = await Promise.all([api("/profiles"), api("/materials"), api("/processes/wet-grip")]);
  const described = Object.entries(process.inputs).filter(([name]) => name !== "profile" && name !== "material");
  const row = ([name, d]) => field(d.title, inputFor(name, d.schema));
  const first = FIRST_INPUTS.map((name) => described.find(([n]) => n === name)).filter(Boolean);
  const rest = described.filter(([name]) => !FIRST_INPUTS.includes(name));
  const form = el("form", { id: "job-form" },
    field("profile", el("select", { name: "profile", required: "" }, ...profiles.profiles.map((p) => el("option", { value: p.id }, `${p.name} (${p.id.slice(0, 8)})`)))),
    field("material", el("select", { name: "material" }, ...materials.materials.map((m) => el("option", { value: m.id }, `${m.name} (${m.id.slice(0, 8)})`)))),
    ...first.map(row),
    el("details", {}, el("summary", {}, "All model settings"), el("div", { class: "more" }, ...rest.map(row))),
    el("button", { type: "submit" }, "Submit job"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    clearError();
    // By name from the form's own controls: `form.elements` is shadowed by
    // the control named "elements" (forms let controls override properties).
    const control = (name) => form.querySelector(`[name="${name}"]`);
    const inputs = { profile: control("profile").value, material: control("material").value };
    for (const [name] of described) {
      const v = valueOf(control(name));
      if (v !== undefined) inputs[name] = v;
    }
    try {
      const info = await api("/processes/wet-grip/execution", { method: "POST", headers: { "content-type": "application/json", accept: "application/json" }, body: JSON.stringify({ inputs }) });
      location.hash = `#/jobs/${info.jobID}`;
    } catch (err) {
      showError(err.message);
    }
  });
  show(mine, el("h2", {}, "Submit a job"), form);
}

async function profilesPage(mine) {
  const list = await api("/profiles");
  const form = el("form", { id: "profile-form" },
    field("profile file (CSV, JSON, CAPTIF, ERD)", el("input", { name: "file", type: "file", required: "" })),
    field("name", el("input", { name: "name" })),
    field("unit", el("select", { name: "unit" }, ...["mm", "um", "m"].map((u) => el("option", { value: u }, u)))),
    field("spacing (mm, one-column CSV)", el("input", { name: "spacing_mm", type: "number", step: "any" })),
    field("crop start (mm)", el("input", { name: "crop_start_mm", type: "number", step: "any" })),
    field("crop end (mm)", el("input", { name: "crop_end_mm", type: "number", step: "any" })),
    field("MPD spike alpha", el("input", { name: "spike_alpha", type: "number", step: "any", value: "3" })),
    el("button", { type: "submit" }, "Upload"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    clearError();
    const f = new FormData(form);
    const q = new URLSearchParams();
    for (const k of ["name", "unit", "spacing_mm", "crop_start_mm", "crop_end_mm", "spike_alpha"]) if (f.get(k)) q.set(k, f.get(k));
    const body = new FormData();
    body.append("file", f.get("file"));
    try {
      const p = await api(`/profiles?${q}`, { method: "POST", body });
      location.hash = `#/profiles/${p.id}`;
    } catch (err) {
      showError(err.message);
    }
  });
  const rows = list.profiles.map((p) => el("tr", {},
    el("td", {}, el("a", { href: `#/profiles/${p.id}` }, p.name)),
    el("td", {}, p.metrics.mpd_mm != null ? p.metrics.mpd_mm.toFixed(3) : "-"),
    el("td", {}, p.metrics.valid ? "valid" : "invalid"),
    el("td", {}, p.metrics.hurst != null ? p.metrics.hurst.toFixed(3) : "-"),
    el("td", {}, p.created)));
  show(mine, el("h2", {}, "Profiles"), form,
    el("table", { id: "profiles" }, el("thead", {}, el("tr", {}, ...["name", "MPD (mm)", "MPD", "Hurst", "created"].map((h) => el("th", {}, h)))), el("tbody", {}, ...rows)));
}

async function profilePage(mine, id) {
  const p = await api(`/profiles/${id}`);
  const m = p.metrics;
  show(mine, el("h2", {}, `Profile ${p.name}`),
    el("dl", {},
      el("dt", {}, "MPD"), el("dd", {}, m.mpd_mm != null ? `${m.mpd_mm.toFixed(4)} mm (${m.valid_segments} of ${m.segments.length} segments valid)` : "-"),
      el("dt", {}, "ETD"), el("dd", {}, m.etd_mm != null ? `${m.etd_mm.toFixed(4)} mm` : "-"),
      el("dt", {}, "rms height"), el("dd", {}, `${m.rms_mm.toFixed(4)} mm`),
      el("dt", {}, "Hurst"), el("dd", {}, m.hurst != null ? m.hurst.toFixed(3) : "-"),
      el("dt", {}, "valid"), el("dd", {}, m.valid ? "yes" : `no: ${m.reasons.join("; ")}`),
      el("dt", {}, "samples"), el("dd", {}, `${m.samples} over ${m.length_mm.toFixed(1)} mm`)),
    el("p", {}, el("a", { href: `/profiles/${id}/data` }, "prepared profile (CSV)")),
    el("div", { class: "plots" }, plot(`/profiles/${id}/plots/profile.svg`, "profile"), plot(`/profiles/${id}/plots/psd.svg`, "power spectrum with the Hurst fit")));
}

async function materialsPage(mine) {
  const list = await api("/materials");
  const builtin = list.materials.find((m) => m.builtin);
  const text = el("textarea", { name: "document", "aria-label": "material document (JSON)" }, builtin ? JSON.stringify(builtin.document, null, 1) : "");
  const form = el("form", { id: "material-form" }, el("label", { class: "wide" }, "material document (JSON)", text), el("button", { type: "submit" }, "Add material"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    clearError();
    try {
      const m = await api("/materials", { method: "POST", headers: { "content-type": "application/json", accept: "application/json" }, body: text.value });
      location.hash = `#/materials/${m.id}`;
    } catch (err) {
      showError(err.message);
    }
  });
  show(mine, el("h2", {}, "Materials"),
    el("ul", {}, ...list.materials.map((m) => el("li", {}, el("a", { href: `#/materials/${m.id}` }, m.name), m.builtin ? " (built-in)" : ""))), form);
}

async function materialPage(mine, id) {
  const m = await api(`/materials/${id}`);
  const t = el("input", { type: "number", step: "any", value: "20", "aria-label": "temperature (degC)" });
  const fig = el("div", { class: "plots" });
  const draw = () => fig.replaceChildren(plot(`/materials/${id}/plots/master-curve.svg?temperature_c=${encodeURIComponent(t.value)}`, `master curve at ${t.value} degC`));
  t.addEventListener("change", draw);
  show(mine, el("h2", {}, `Material ${m.name}`), el("p", {}, el("label", {}, "temperature (degC) ", t)), fig);
  draw();
}

// The key form: the key goes to POST /session, which keeps it in an
// HttpOnly cookie (so plots, downloads and event streams carry it too).
function keyPage(mine, why) {
  const input = el("input", { type: "password", id: "api-key", autocomplete: "current-password", "aria-label": "API key", required: "" });
  const form = el("form", { id: "key-form" },
    el("p", {}, "This server needs an API key (ask its operator; `wetgrip keys create` makes one)."),
    el("label", {}, "API key ", input), " ", el("button", { type: "submit" }, "Sign in"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    clearError();
    try {
      await api("/session", { method: "POST", headers: { "content-type": "application/json", accept: "application/json" }, body: JSON.stringify({ key: input.value }) });
      route();
    } catch (err) {
      showError(err.message);
    }
  });
  show(mine, el("h2", {}, "Sign in"), form);
  if (why) showError(why);
  input.focus();
}

async function route() {
  closeStreams();
  clearError();
  const [path, query] = (location.hash.slice(1) || "/jobs").split("?");
  const params = new URLSearchParams(query || "");
  const parts = path.split("/").filter(Boolean);
  try {
    const mine = ++generation;
    if (parts[0] === "jobs" && parts[1]) await jobPage(mine, parts[1]);
    else if (parts[0] === "new") await newJobPage(mine);
    else if (parts[0] === "profiles" && parts[1]) await profilePage(mine, parts[1]);
    else if (parts[0] === "profiles") await profilesPage(mine);
    else if (parts[0] === "materials" && parts[1]) await materialPage(mine, parts[1]);
    else if (parts[0] === "materials") await materialsPage(mine);
    else await jobsPage(mine, params);
    if (mine === generation) main.focus();
  } catch (e) {
    if (e instanceof KeyNeeded) keyPage(generation);
    else showError(e.message);
  }
}

window.addEventListener("hashchange", route);
route();
