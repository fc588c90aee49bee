// The operator's page: draws what the hmi node pushes over /ws, sends commands to /api/*.
// Everything it knows of the cell (field names, units, limits, labels) comes from the
// node's config message, which reads the contract; who the user is and what each button
// would say to them comes from /api/me (the server decides, and refuses anyway).
"use strict";

const $ = (id) => document.getElementById(id);
let config = null;
let planner = {};
let plannerFormFilled = false;
const series = { t: [], ram: [], ref: [], ma: [], servo: [] };
let dirty = false;
let newestDrawnS = null; // sample time (s, wall clock) of the newest sample on screen
let plots = null;
const PLOT_HEIGHT = 150;

// ---------------------------------------------------------------- measurement
// Each animation frame records how far the view is behind the cell (now minus the stamp
// of the newest sample drawn); each redraw records its time. hmiMeasure() sums them up.
const stats = { redraws: [], lags: [] };
const STATS_KEEP_MS = 120000;

function trimStats(now) {
  while (stats.redraws.length && stats.redraws[0] < now - STATS_KEEP_MS) stats.redraws.shift();
  while (stats.lags.length && stats.lags[0][0] < now - STATS_KEEP_MS) stats.lags.shift();
}

function quantile(sorted, q) {
  if (!sorted.length) return null;
  return sorted[Math.min(sorted.length - 1, Math.floor(q * sorted.length))];
}

window.hmiMeasure = function (sinceMs) {
  const now = Date.now();
  const from = sinceMs === undefined ? now - 10000 : sinceMs;
  const redraws = stats.redraws.filter((t) => t >= from);
  const lags = stats.lags.filter((l) => l[0] >= from).map((l) => l[1]).sort((a, b) => a - b);
  const seconds = (now - from) / 1000;
  // Redraw rate per whole second of the window: the slowest second is what a person sees.
  const perSecond = [];
  for (let s = from; s + 1000 <= now; s += 1000) {
    perSecond.push(redraws.filter((t) => t >= s && t < s + 1000).length);
  }
  perSecond.sort((a, b) => a - b);
  return {
    seconds: seconds, redraws: redraws.length, redraw_hz: redraws.length / seconds,
    redraw_hz_slowest_second: perSecond.length ? perSecond[0] : null,
    lag_samples: lags.length, lag_p50_s: quantile(lags, 0.5), lag_p99_s: quantile(lags, 0.99),
    lag_max_s: lags.length ? lags[lags.length - 1] : null, now_ms: now,
  };
};

// What is on screen, for a test: the newest sample drawn and the ram's span in the plot.
window.hmiView = function () {
  const ram = series.ram;
  return {
    newest_s: newestDrawnS, samples: series.t.length,
    ram_min_m: ram.length ? Math.min(...ram) : null, ram_max_m: ram.length ? Math.max(...ram) : null,
    ram_last_m: ram.length ? ram[ram.length - 1] : null,
  };
};

// ---------------------------------------------------------------- plots
function makePlot(el, yRange, lines) {
  const opts = {
    width: el.parentElement.clientWidth - 20, height: PLOT_HEIGHT,
    scales: { x: { time: true }, y: { range: yRange } },
    series: [{}, ...lines.map((l) => ({ label: l[0], stroke: l[1], width: l[2] || 1.5, points: { show: false } }))],
    axes: [{}, { size: 60 }],
    legend: { show: lines.length > 1, live: false }, // one line: the title says what it is
    cursor: { show: false },
  };
  return new uPlot(opts, [[], ...lines.map(() => [])], el);
}

function buildPlots() {
  const mm = (v) => v * 1000;
  plots = {
    ram: makePlot($("plot-ram"), config.ram_range_m.map((v, i) => v + (i ? 0.05 : -0.02)),
                  [["measured (m)", "#1d4ed8", 2], ["reference (m)", "#dc2626", 1.2]]),
    valve: makePlot($("plot-valve"), config.valve_range_ma, [["valve (mA)", "#047857", 1.5]]),
    servo: makePlot($("plot-servo"), config.servo_range_m.map(mm), [["servo (mm)", "#7c3aed", 1.5]]),
  };
}

function appendSamples(s) {
  if (!s.t.length) return;
  for (const k of Object.keys(series)) {
    for (const v of s[k]) series[k].push(v);
  }
  const oldest = series.t[series.t.length - 1] - config.history_s;
  let cut = 0;
  while (cut < series.t.length && series.t[cut] < oldest) cut++;
  if (cut) for (const k of Object.keys(series)) series[k].splice(0, cut);
  dirty = true;
}

function redraw() {
  const t = series.t;
  plots.ram.setData([t, series.ram, series.ref]);
  plots.valve.setData([t, series.ma]);
  plots.servo.setData([t, series.servo.map((v) => v * 1000)]);
  newestDrawnS = t.length ? t[t.length - 1] : null;
}

function frame() {
  const now = Date.now();
  if (plots && dirty) {
    dirty = false;
    redraw();
    stats.redraws.push(now);
  }
  if (newestDrawnS !== null) stats.lags.push([now, now / 1000 - newestDrawnS]);
  trimStats(now);
  requestAnimationFrame(frame);
}

// ---------------------------------------------------------------- state and tables
function setBadge(el, text, kind) {
  el.textContent = text;
  el.className = "badge " + kind;
}

function fmt(v, digits) {
  return v === null || v === undefined ? "?" : Number(v).toFixed(digits);
}

function onTick(m) {
  appendSamples(m.samples);
  const st = m.state;
  if (m.stale || !st) {
    const age = m.status_age_s === null ? "no controller status" :
      `STALE: no controller status for ${fmt(m.status_age_s, 1)} s`;
    setBadge($("safety"), age, "bad");
  } else if (st.estop) {
    setBadge($("safety"), "ESTOP latched", "bad");
  } else if (st.armed) {
    setBadge($("safety"), "ARMED", "ok");
  } else {
    setBadge($("safety"), m.safety === "stale" ? "DISARMED (state stale)" : "DISARMED", "warn");
  }
  if (st) {
    $("mode").textContent = `mode ${st.mode}` + (m.safety ? ` · controller ${m.safety}` : "");
    $("readout").textContent = `ram ${fmt(st.ram_m, 3)} m  ref ${fmt(st.reference_m, 3)} m  ` +
      `valve ${fmt(st.valve_ma, 2)} mA  servo ${fmt(st.servo_m * 1000, 2)} mm`;
  }
}

function onConfig(m) {
  config = m;
  if (!plots) buildPlots();
  const form = $("planner-form");
  form.innerHTML = "";
  for (const f of m.planner_fields) {
    const label = document.createElement("label");
    label.title = f.description;
    const name = document.createElement("span");
    name.textContent = f.title + (f.unit ? ` (${f.unit})` : "");
    let input;
    if (f.choices.length) {
      input = document.createElement("select");
      for (const c of f.choices) {
        const o = document.createElement("option");
        o.value = o.textContent = c;
        input.appendChild(o);
      }
    } else {
      input = document.createElement("input");
      input.type = "text"; // text, so what was typed reaches the planner, which judges it
      input.inputMode = "decimal";
    }
    input.id = "field-" + f.name;
    input.name = f.name;
    const current = document.createElement("span");
    current.className = "current";
    current.id = "current-" + f.name;
    label.append(name, input, current);
    form.appendChild(label);
  }
  plannerFormFilled = false;
  showPlanner();
  fillParameterForm();
  if (access) applyAccess(access); // the new form's fields, enabled or not by the role
}

// The engineer's form: a node, one of its parameters (the contract's specs), a value.
function fillParameterForm() {
  const nodes = $("parameter-node");
  const chosen = nodes.value;
  nodes.innerHTML = "";
  for (const node of Object.keys(config.parameters)) {
    const o = document.createElement("option");
    o.value = o.textContent = node;
    nodes.appendChild(o);
  }
  if (chosen && config.parameters[chosen]) nodes.value = chosen;
  fillParameterNames();
}

function fillParameterNames() {
  const names = $("parameter-name");
  names.innerHTML = "";
  for (const p of config.parameters[$("parameter-node").value] || []) {
    const o = document.createElement("option");
    o.value = p.name;
    o.textContent = p.name + (p.unit ? ` (${p.unit})` : "");
    names.appendChild(o);
  }
  showParameterHelp();
}

function showParameterHelp() {
  const p = (config.parameters[$("parameter-node").value] || []).find((q) => q.name === $("parameter-name").value);
  if (!p) { $("parameter-help").textContent = ""; return; }
  const range = p.choices.length ? `one of ${p.choices.join(", ")}` :
    (p.min !== null || p.max !== null) ? `range [${p.min}, ${p.max}]${p.unit ? " " + p.unit : ""}` : "";
  $("parameter-help").textContent = `${p.description}; default ${p.default}${range ? "; " + range : ""}`;
}
$("parameter-node").addEventListener("change", fillParameterNames);
$("parameter-name").addEventListener("change", showParameterHelp);
$("parameter-set").addEventListener("click", () => command("parameters", {
  node: $("parameter-node").value, name: $("parameter-name").value, value: $("parameter-value").value }));
$("parameter-form").addEventListener("submit", (e) => {
  e.preventDefault();
  if (!$("parameter-set").disabled) $("parameter-set").click();
});

function showPlanner() {
  if (!config) return;
  for (const f of config.planner_fields) {
    const v = planner[f.name];
    const cur = $("current-" + f.name);
    if (cur) cur.textContent = v === undefined ? "" : `now ${v}${f.unit ? " " + f.unit : ""}`;
    if (!plannerFormFilled && v !== undefined) $("field-" + f.name).value = v;
  }
  if (Object.keys(planner).length) plannerFormFilled = true;
}

function onDiagnostics(m) {
  const body = $("diagnostics").tBodies[0];
  body.innerHTML = "";
  for (const n of m.nodes) {
    const tr = body.insertRow();
    tr.dataset.node = n.name;
    tr.insertCell().textContent = n.name;
    const level = tr.insertCell();
    level.textContent = n.level;
    level.className = "level-" + n.level;
    tr.insertCell().textContent = n.message;
  }
}

// How a blow log cell shows, by its column's format (the unit its contract label names).
const BLOW_FORMATS = {
  "clock": (v) => new Date(v * 1000).toLocaleTimeString(),
  "J": (v) => fmt(v, 0), "%": (v) => fmt(v, 1), "m": (v) => fmt(v, 4), "m/s": (v) => fmt(v, 2),
  "": (v) => v,
};

function onBlows(m) {
  const table = $("blows");
  const columns = config.blow_columns;
  if (!table.tHead.rows.length) {
    const tr = table.tHead.insertRow();
    for (const c of columns) {
      const th = document.createElement("th");
      th.textContent = c.title + (c.unit ? ` (${c.unit})` : "");
      tr.appendChild(th);
    }
  }
  const body = table.tBodies[0];
  body.innerHTML = "";
  for (const row of m.rows.slice().reverse()) {
    const tr = body.insertRow();
    tr.className = "blow";
    for (const c of columns) {
      const td = tr.insertCell();
      td.textContent = (BLOW_FORMATS[c.format] || BLOW_FORMATS[""])(row[c.key]);
      td.dataset.label = c.key;
      td.dataset.value = row[c.key];
      if (c.derived) td.dataset.derived = "1";
    }
  }
  const target = planner.target_height_m;
  if (m.progress === null || m.progress === undefined) {
    $("progress").value = 0;
    $("progress-text").textContent = "no target or workpiece height known";
  } else {
    $("progress").value = m.progress;
    $("progress-text").textContent = `workpiece ${fmt(m.workpiece_height_m * 1000, 1)} mm, ` +
      `from ${fmt(planner.workpiece_height_m * 1000, 1)} mm towards ${fmt(target * 1000, 1)} mm: ` +
      `${fmt(m.progress * 100, 0)} %`;
  }
  $("rate").textContent = m.rate_per_min === null ? `blow rate: ${m.count} blow(s), fewer than two` :
    `blow rate: ${fmt(m.rate_per_min, 1)} /min over the last blows (set ${planner.blow_rate_per_min} /min for continuous)`;
}

function onHistory(m) {
  for (const k of Object.keys(series)) series[k].length = 0;
  appendSamples(m.samples);
}

// ---------------------------------------------------------------- push channel
let socket = null;

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  socket = ws;
  ws.onopen = () => setBadge($("link"), "connected", "ok");
  ws.onclose = async () => {
    if (socket !== ws) return; // replaced (a log-out, a new log-in)
    socket = null;
    setBadge($("link"), "disconnected: retrying", "bad");
    // Refused or closed because the session ended? Then the log-in screen, not a retry.
    const me = await whoAmI();
    if (me && me.login_required) { showLogin("Your session ended: log in again."); return; }
    setTimeout(() => { if (!socket && access && !access.login_required) connect(); }, 1000);
  };
  ws.onmessage = (event) => {
    const m = JSON.parse(event.data);
    if (m.type === "tick") { if (config) onTick(m); }
    else if (m.type === "config") onConfig(m);
    else if (m.type === "planner") { planner = m.values; showPlanner(); }
    else if (m.type === "diagnostics") onDiagnostics(m);
    else if (m.type === "blows") { if (config) onBlows(m); jobsChanged(); }
    else if (m.type === "history") onHistory(m);
  };
}

// ---------------------------------------------------------------- commands
async function post(path, body) {
  try {
    const response = await fetch(path, {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body || {}),
    });
    const answer = await response.json();
    answer.status = response.status;
    return answer;
  } catch (err) {
    return { ok: false, status: 0, message: `no answer from the page's server (${err})` };
  }
}

async function command(name, body) {
  const reply = $("reply");
  reply.className = "reply";
  reply.textContent = `${name}: waiting for the cell`;
  const answer = await post(`/api/${name}`, body);
  reply.className = "reply " + (answer.ok ? "ok" : "refused");
  reply.textContent = `${name}: ${answer.ok ? "ok" : "failed"}: ${answer.message}`;
  reply.dataset.command = name;
  reply.dataset.ok = answer.ok;
  reply.dataset.status = answer.status;
  reply.dataset.seq = Number(reply.dataset.seq || 0) + 1; // one more answer shown
  if (answer.status === 401) showLogin(answer.message);
  return answer;
}
window.hmiCommand = command; // for a test: what the server says to a button the page disables

function plannerForm() {
  const values = {};
  for (const f of config.planner_fields) values[f.name] = $("field-" + f.name).value;
  return values;
}

const COMMAND_BUTTONS = ["arm", "disarm", "estop", "reset", "strike", "stop"];
for (const name of COMMAND_BUTTONS) {
  $(name).addEventListener("click", () => command(name));
}
$("apply").addEventListener("click", () => command("planner", plannerForm()));
$("planner-form").addEventListener("submit", (e) => {
  e.preventDefault();
  if (!$("apply").disabled) command("planner", plannerForm());
});

// ---------------------------------------------------------------- who is logged in
let access = null; // the newest /api/me

async function whoAmI() {
  try {
    const response = await fetch("/api/me");
    return await response.json();
  } catch (err) {
    return null;
  }
}

function applyAccess(me) {
  access = me;
  const badge = $("access");
  if (me.open) {
    badge.textContent = "OPEN PAGE: no accounts, anyone on this computer can drive the hammer";
    badge.className = "badge open";
    badge.title = "Create an account with hmi_accounts (docs/HMI.md) to require a log-in.";
  } else {
    badge.textContent = me.user ? `${me.user} (${me.role})` : "not logged in";
    badge.className = "badge plain";
    badge.title = me.tls ? "served over TLS" : "";
  }
  badge.dataset.user = me.user || "";
  badge.dataset.role = me.role || "";
  $("logout").hidden = me.open || !me.user;
  // Buttons the role may not use: disabled, the reason on hover. The server refuses anyway.
  for (const name of COMMAND_BUTTONS) {
    const reason = me.allowed[name];
    $(name).disabled = !!reason;
    $(name).title = reason || "";
  }
  const program = me.allowed.planner;
  $("apply").disabled = !!program;
  $("apply").title = program || "";
  for (const input of $("planner-form").querySelectorAll("input, select")) input.disabled = !!program;
  const engineering = me.allowed.parameters;
  for (const el of [$("parameter-set"), ...$("parameter-form").querySelectorAll("input, select")]) {
    el.disabled = !!engineering;
    el.title = engineering || "";
  }
  $("tab-audit").disabled = !!me.views.audit;
  $("tab-audit").title = me.views.audit || "";
  $("tab-jobs").disabled = !!me.views.jobs;
}

function showLogin(message) {
  if (socket) { const ws = socket; socket = null; ws.close(); }
  access = null;
  setBadge($("link"), "not logged in", "bad");
  $("login").hidden = false;
  $("login-reply").className = "reply" + (message ? " refused" : "");
  $("login-reply").textContent = message || "\u00a0";
  $("login-password").value = "";
  $("login-user").focus();
}

function startPage(me) {
  $("login").hidden = true;
  applyAccess(me);
  if (!socket) connect();
}

$("login-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const reply = $("login-reply");
  reply.className = "reply";
  reply.textContent = "checking...";
  const answer = await post("/api/login", { username: $("login-user").value, password: $("login-password").value });
  reply.dataset.seq = Number(reply.dataset.seq || 0) + 1;
  reply.dataset.status = answer.status;
  if (answer.ok) {
    $("login-password").value = "";
    reply.textContent = "\u00a0";
    startPage(answer);
  } else {
    reply.className = "reply refused";
    reply.textContent = answer.message;
  }
});

$("logout").addEventListener("click", async () => {
  await post("/api/logout");
  showLogin("Logged out.");
});

// ---------------------------------------------------------------- views: cell, jobs, audit
function showView(id) {
  for (const tab of document.querySelectorAll("button.tab")) {
    tab.classList.toggle("active", tab.dataset.view === id);
    $(tab.dataset.view).hidden = tab.dataset.view !== id;
  }
  if (id === "view-jobs") loadJobs();
  if (id === "view-audit") loadAudit();
}
for (const tab of document.querySelectorAll("button.tab")) {
  tab.addEventListener("click", () => showView(tab.dataset.view));
}

// A records field as text; its column (title, unit, clock) comes with the records from the
// server (page_model.record_columns). A clock is local date and time (a simulated one, s).
function cellText(column, v) {
  if (v === null || v === undefined) return "";
  if (typeof v === "number" && column && column.clock && v > 1e8) return new Date(v * 1000).toLocaleString();
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toPrecision(6).replace(/\.?0+$/, "");
  if (typeof v === "object") return JSON.stringify(v);
  return String(v);
}

function titleOf(column, key) {
  if (!column) return key.replace(/_/g, " ");
  return column.title + (column.unit ? ` (${column.unit})` : "");
}

// Columns of a list of records: every key, in the order first seen (nested lists left out).
function columnsOf(rows) {
  const keys = [];
  for (const r of rows) for (const k of Object.keys(r)) if (!keys.includes(k) && !Array.isArray(r[k])) keys.push(k);
  return keys;
}

function fillTable(table, rows, keys, columns) {
  table.tHead.innerHTML = "";
  const head = table.tHead.insertRow();
  for (const c of keys) {
    const th = document.createElement("th");
    th.textContent = titleOf(columns[c], c);
    head.appendChild(th);
  }
  const body = table.tBodies[0];
  body.innerHTML = "";
  for (const r of rows) {
    const tr = body.insertRow();
    for (const c of keys) {
      const td = tr.insertCell();
      td.textContent = cellText(columns[c], r[c]);
      td.dataset.label = c;
    }
  }
  return body;
}

async function getJson(path) {
  try {
    const response = await fetch(path);
    const answer = await response.json();
    answer.status = response.status;
    return answer;
  } catch (err) {
    return { ok: false, status: 0, message: `no answer from the page's server (${err})` };
  }
}

function setStatus(el, answer, text) {
  el.className = "small" + (answer.ok ? "" : " status-bad");
  el.textContent = answer.ok ? text : answer.message;
  el.dataset.ok = answer.ok;
  el.dataset.seq = Number(el.dataset.seq || 0) + 1;
  if (answer.status === 401) showLogin(answer.message);
}

let selectedJob = null;
let jobsTimer = null;

function jobsChanged() { // a blow came: the open Jobs view refreshes, at most once a second
  if ($("view-jobs").hidden || jobsTimer) return;
  jobsTimer = setTimeout(() => { jobsTimer = null; loadJobs(); }, 1000);
}

async function loadJobs() {
  const answer = await getJson("/api/jobs");
  const jobs = answer.ok ? answer.jobs : [];
  setStatus($("jobs-status"), answer, jobs.length ? `the newest ${jobs.length} job(s); click one for its blows` :
    "no job in the records yet");
  const body = fillTable($("jobs"), jobs, columnsOf(jobs), answer.columns || {});
  [...body.rows].forEach((tr, i) => {
    const id = jobs[i].job_id;
    tr.dataset.jobId = id;
    tr.className = "job" + (id === selectedJob ? " selected" : "");
    tr.addEventListener("click", () => loadJob(id));
  });
  if (selectedJob) loadJob(selectedJob);
}

let jobPlot = null;

async function loadJob(id) {
  selectedJob = id;
  for (const tr of $("jobs").tBodies[0].rows) tr.classList.toggle("selected", tr.dataset.jobId === id);
  const answer = await getJson(`/api/jobs/${id}`);
  if (!answer.ok) { setStatus($("jobs-status"), answer, ""); return; }
  const job = answer.job;
  $("job").hidden = false;
  $("job").dataset.jobId = id;
  $("job-id").textContent = id;
  $("job-csv").href = `/api/jobs/${id}.csv`;
  $("job-csv").download = `job-${id}.csv`;
  $("job-json").href = `/api/jobs/${id}`;
  $("job-json").download = `job-${id}.json`;
  const summary = $("job-summary").tBodies[0];
  summary.innerHTML = "";
  for (const [k, v] of Object.entries(job)) {
    if (k === "blows" || k === "events") continue;
    const tr = summary.insertRow();
    tr.insertCell().textContent = titleOf(answer.columns[k], k);
    tr.insertCell().textContent = cellText(answer.columns[k], v);
  }
  const blows = job.blows || [];
  const blowBody = fillTable($("job-blows"), blows, columnsOf(blows), answer.columns);
  for (const tr of blowBody.rows) tr.className = "job-blow";
  fillTable($("job-events"), job.events || [], columnsOf(job.events || []), answer.columns);
  const x = blows.map((b, i) => i + 1);
  const data = [x, blows.map((b) => b.requested_energy_j ?? null), blows.map((b) => b.delivered_energy_j ?? null)];
  if (!jobPlot) {
    jobPlot = new uPlot({
      width: Math.max(400, $("job").clientWidth - 30), height: 200,
      scales: { x: { time: false, range: (u, min, max) => [min - 0.5, max + 0.5] } },
      series: [{ label: "blow" }, { label: "requested (J)", stroke: "#dc2626", points: { show: true } },
               { label: "delivered (J)", stroke: "#1d4ed8", width: 2, points: { show: true } }],
      axes: [{ label: "blow", incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000] }, { size: 60 }],
      legend: { live: false }, cursor: { show: false },
    }, data, $("plot-job"));
  } else {
    jobPlot.setData(data);
  }
}

async function loadAudit() {
  const answer = await getJson("/api/audit");
  const entries = answer.ok ? answer.entries : [];
  setStatus($("audit-status"), answer, entries.length ? `the newest ${entries.length} entries` : "no entry yet");
  fillTable($("audit"), entries, columnsOf(entries), answer.columns || {});
}
$("jobs-refresh").addEventListener("click", loadJobs);
$("audit-refresh").addEventListener("click", loadAudit);

window.addEventListener("resize", () => {
  if (!plots) return;
  for (const p of Object.values(plots)) p.setSize({ width: $("plots").clientWidth - 20, height: PLOT_HEIGHT });
});

(async () => {
  const me = await whoAmI();
  if (!me) { setBadge($("link"), "no answer from the page's server", "bad"); return; }
  if (me.login_required) showLogin(""); else startPage(me);
})();
requestAnimationFrame(frame);
