// The operator's page: draws what the hmi node pushes over /ws, sends commands to /api/*.
// Everything it knows of the cell (field names, units, limits, labels) comes from the
// node's config message, which reads the contract.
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
}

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
function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => setBadge($("link"), "connected", "ok");
  ws.onclose = () => {
    setBadge($("link"), "disconnected: retrying", "bad");
    setTimeout(connect, 1000);
  };
  ws.onmessage = (event) => {
    const m = JSON.parse(event.data);
    if (m.type === "tick") { if (config) onTick(m); }
    else if (m.type === "config") onConfig(m);
    else if (m.type === "planner") { planner = m.values; showPlanner(); }
    else if (m.type === "diagnostics") onDiagnostics(m);
    else if (m.type === "blows") { if (config) onBlows(m); }
    else if (m.type === "history") onHistory(m);
  };
}

// ---------------------------------------------------------------- commands
async function command(name, body) {
  const reply = $("reply");
  reply.className = "reply";
  reply.textContent = `${name}: waiting for the cell`;
  let answer;
  try {
    const response = await fetch(`/api/${name}`, {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body || {}),
    });
    answer = await response.json();
  } catch (err) {
    answer = { ok: false, message: `no answer from the page's server (${err})` };
  }
  reply.className = "reply " + (answer.ok ? "ok" : "refused");
  reply.textContent = `${name}: ${answer.ok ? "ok" : "failed"}: ${answer.message}`;
  reply.dataset.command = name;
  reply.dataset.ok = answer.ok;
  reply.dataset.seq = Number(reply.dataset.seq || 0) + 1; // one more answer shown
}

function plannerForm() {
  const values = {};
  for (const f of config.planner_fields) values[f.name] = $("field-" + f.name).value;
  return values;
}

for (const name of ["arm", "disarm", "estop", "reset", "strike", "stop"]) {
  $(name).addEventListener("click", () => command(name));
}
$("apply").addEventListener("click", () => command("planner", plannerForm()));
$("planner-form").addEventListener("submit", (e) => { e.preventDefault(); command("planner", plannerForm()); });

window.addEventListener("resize", () => {
  if (!plots) return;
  for (const p of Object.values(plots)) p.setSize({ width: $("plots").clientWidth - 20, height: PLOT_HEIGHT });
});

connect();
requestAnimationFrame(frame);
