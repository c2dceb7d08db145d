// nervo dashboard: polls the server's JSON (host/dashboard.py) and draws with uPlot.
// No framework and no build step: this file is served as it is.
"use strict";

const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                "#7f7f7f", "#bcbd22", "#17becf"];
const RUN_POLL_MS = 1000;
const ROBOT_POLL_MS = 250;
const KEEP_SAMPLES = 400;

const $ = (id) => document.getElementById(id);
const fmt = (v, d = 3) => (v === null || v === undefined) ? "-" : Number(v).toFixed(d);

function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined) e.textContent = text;
  if (cls) e.className = cls;
  return e;
}

function chartWidth(box) {
  return Math.max(320, box.clientWidth || box.parentElement.clientWidth - 20);
}

async function getJSON(url, opts) {
  const r = await fetch(url, opts);
  const body = await r.json();
  if (!r.ok) throw new Error(body.error || r.statusText);
  return body;
}

// ---- runs ----------------------------------------------------------------------------------

const run = { name: null, chart: null, gif: null, seriesKey: "" };

function fitnessSeries(hasWorst, heldout) {
  const s = [{ label: "generation" },
    { label: "best", stroke: COLORS[0], width: 2 },
    { label: "mean", stroke: COLORS[1] }];
  if (hasWorst) s.push({ label: "worst", stroke: COLORS[7] });
  s.push({ label: "best ever", stroke: COLORS[2], dash: [4, 4] });
  Object.keys(heldout).forEach((k, i) => {
    const c = COLORS[(3 + i) % COLORS.length];
    s.push({ label: `held-out mean (${k})`, stroke: c, fill: c,
             paths: () => null, points: { show: true, size: 9, fill: c } });
  });
  return s;
}

function drawRun(st) {
  const log = st.log;
  const hasWorst = log.length > 0 && log.every((h) => "worst" in h);
  const gens = log.map((h) => h.generation);
  const data = [gens, log.map((h) => h.best), log.map((h) => h.mean)];
  if (hasWorst) data.push(log.map((h) => h.worst));
  data.push(log.map((h) => h.best_ever));
  for (const k of Object.keys(st.heldout)) {
    // nervo evaluate-servo's held-out mean, drawn at the last generation
    data.push(gens.map((g, i) => (i === gens.length - 1 ? st.heldout[k].mean_m : null)));
  }
  const key = `${hasWorst}|${Object.keys(st.heldout).join(",")}`;
  const box = $("fitness-chart");
  if (!run.chart || run.seriesKey !== key) {
    if (run.chart) run.chart.destroy();
    run.chart = new uPlot({ width: chartWidth(box), height: 280, series: fitnessSeries(hasWorst, st.heldout),
                            axes: [{ label: "generation" }, { label: "fitness (m forward)" }],
                            scales: { x: { time: false } } }, data, box);
    run.seriesKey = key;
  } else {
    run.chart.setData(data);
  }
  box.dataset.points = String(gens.length);
  box.dataset.lastBest = log.length ? String(log[log.length - 1].best) : "";

  const target = st.target_generations;
  $("gen-done").textContent = target ? `${st.generations_done} / ${target}` : `${st.generations_done}`;
  $("best-ever").textContent = log.length ? `${fmt(log[log.length - 1].best_ever)} m` : "-";
  $("gen-rate").textContent = st.generations_per_min ? `${fmt(st.generations_per_min, 2)} gen/min` : "-";
  $("eta").textContent = target && st.generations_done >= target ? "done"
    : (st.eta || (target ? "-" : "unknown (no target in the run's files)"));
  $("run-updated").textContent = st.updated_s ? `files updated ${new Date(st.updated_s * 1000).toLocaleTimeString()}` : "";

  const ho = Object.entries(st.heldout).map(([k, v]) =>
    `held-out on ${k}: mean ${fmt(v.mean_m)} m, median ${fmt(v.median_m)} m, worst ${fmt(v.worst_m)} m over ${v.trials} trials`);
  $("heldout").textContent = ho.length ? ho.join("; ") : "no held-out check in this run (nervo evaluate-servo ... --json > DIR/heldout_flat.json)";

  if (st.gif !== run.gif) {
    run.gif = st.gif;
    const gb = $("gif-box");
    gb.textContent = "";
    if (st.gif) {
      const img = el("img");
      img.src = st.gif;
      img.alt = "the walk";
      gb.appendChild(img);
    } else {
      gb.textContent = "none yet (nervo replay DIR/best.gait --render DIR/walk.gif)";
    }
  }

  const ft = $("formulas");
  ft.textContent = "";
  const best = st.best;
  if (best && best.feed) {
    $("best-title").textContent = `${best.selected || ""}, fitness ${fmt(best.best_fitness)} at generation ${best.best_generation}`;
    best.feed.forEach((f, i) => {
      const tr = el("tr");
      tr.appendChild(el("td", best.neurons ? best.neurons[i] : `neuron ${i}`));
      tr.appendChild(el("td", f));
      ft.appendChild(tr);
    });
  } else {
    $("best-title").textContent = "(best.json is written when the run ends)";
  }

  const tb = $("settings");
  tb.textContent = "";
  const rows = Object.entries(st.settings || {}).concat(Object.entries(st.versions || {}).map(([k, v]) => [`version ${k}`, v]));
  for (const [k, v] of rows) {
    if (v === null || v === undefined) continue;
    const tr = el("tr");
    tr.appendChild(el("th", k));
    tr.appendChild(el("td", typeof v === "object" ? JSON.stringify(v) : String(v)));
    tb.appendChild(tr);
  }
}

async function pollRun() {
  if (run.name === null) {
    // no run yet under RUNS_DIR: look again until one appears
    try {
      const ov = await getJSON("/api/overview");
      if (ov.runs.length) {
        const sel = $("run-select");
        for (const r of ov.runs) sel.appendChild(el("option", r === "." ? ov.runs_dir : r)).value = r;
        run.name = ov.runs[ov.runs.length - 1];
        sel.value = run.name;
        $("run-updated").textContent = "";
      }
    } catch (e) { /* the next poll tries again */ }
  } else {
    try {
      drawRun(await getJSON(`/api/run?name=${encodeURIComponent(run.name)}`));
      $("conn").textContent = "";
    } catch (e) {
      $("conn").textContent = `run: ${e.message}`;
    }
  }
  setTimeout(pollRun, RUN_POLL_MS);
}

// ---- robot ---------------------------------------------------------------------------------

const robot = { since: 0, samples: [], imu: [], jointChart: null, loadChart: null, imuChart: null, names: [] };

function jointCharts(names) {
  const jbox = $("joint-chart"), lbox = $("load-chart");
  const js = [{ label: "t (s)" }], ls = [{ label: "t (s)" }];
  names.forEach((n, j) => {
    const c = COLORS[j % COLORS.length];
    js.push({ label: `${n} goal`, stroke: c, width: 1.5 });
    js.push({ label: `${n} present`, stroke: c, dash: [5, 4] });
    ls.push({ label: n, stroke: c });
  });
  const axes = (y) => [{ label: "time (s)" }, { label: y }];
  robot.jointChart = new uPlot({ width: chartWidth(jbox), height: 260, series: js, axes: axes("rad"),
                                 scales: { x: { time: false } } }, [[]].concat(js.slice(1).map(() => [])), jbox);
  robot.loadChart = new uPlot({ width: chartWidth(lbox), height: 160, series: ls, axes: axes("load (raw)"),
                                scales: { x: { time: false } } }, [[]].concat(ls.slice(1).map(() => [])), lbox);
}

function drawRobot(st) {
  $("robot-port").textContent = st.port;
  const status = st.status || {};
  const se = $("robot-state");
  se.textContent = status.run_state || "-";
  se.className = status.run_state ? `state-${status.run_state.replace(/ /g, "-")}` : "";
  $("robot-stop").textContent = status.stop_reason ? `${status.stop_reason}${status.stop_text ? ": " + status.stop_text : ""}` : "-";
  $("robot-ticks").textContent = status.ticks !== undefined ? String(status.ticks) : "-";
  if (st.info) {
    $("robot-board").textContent = `${st.info.board}, firmware ${st.info.firmware}`;
    $("robot-body").textContent = `${st.info.body || "none loaded"} (${st.info.joints} joints)`;
  }
  if (st.error) $("robot-msg").textContent = st.error;

  if (!robot.jointChart && st.joint_names.length) {
    robot.names = st.joint_names;
    jointCharts(robot.names);
  }
  robot.samples = robot.samples.concat(st.samples).slice(-KEEP_SAMPLES);
  robot.imu = robot.imu.concat(st.imu).slice(-KEEP_SAMPLES);
  robot.since = st.seq;
  const s = robot.samples;
  if (robot.jointChart && s.length) {
    const t0 = s[0].time_us;
    const t = s.map((r) => ((r.time_us - t0) >>> 0) / 1e6);
    const jd = [t], ld = [t];
    robot.names.forEach((_, j) => {
      jd.push(s.map((r) => r.goal_rad[j]));
      jd.push(s.map((r) => r.present_rad[j]));
      ld.push(s.map((r) => r.load_raw[j]));
    });
    robot.jointChart.setData(jd);
    robot.loadChart.setData(ld);
    const last = s[s.length - 1];
    const box = $("joint-chart");
    box.dataset.samples = String(s.length);
    box.dataset.lastTick = String(last.tick);
    const b = last.bus;
    $("robot-bus").textContent = `tick ${last.tick_us} us, ${last.overruns} overruns, ${b.timeouts} timeouts, ${b.corrupt} corrupt`;
    const jt = $("joint-table");
    jt.textContent = "";
    const hd = el("tr");
    ["joint", "goal rad", "present rad", "load"].forEach((h) => hd.appendChild(el("th", h)));
    jt.appendChild(hd);
    robot.names.forEach((n, j) => {
      const tr = el("tr");
      tr.appendChild(el("td", n));
      tr.appendChild(el("td", fmt(last.goal_rad[j])));
      const p = el("td", fmt(last.present_rad[j]));
      p.className = "present";
      tr.appendChild(p);
      tr.appendChild(el("td", String(last.load_raw[j])));
      jt.appendChild(tr);
    });
  }
  if (robot.imu.length) {
    $("imu-box").hidden = false;
    const ibox = $("imu-chart");
    if (!robot.imuChart) {
      robot.imuChart = new uPlot({ width: chartWidth(ibox), height: 160,
        series: [{ label: "tick" }, { label: "pitch", stroke: COLORS[0] }, { label: "roll", stroke: COLORS[1] }],
        axes: [{ label: "tick" }, { label: "deg" }], scales: { x: { time: false } } }, [[], [], []], ibox);
    }
    const m = robot.imu;
    robot.imuChart.setData([m.map((r) => r.tick), m.map((r) => r.pitch_deg), m.map((r) => r.roll_deg)]);
  }
}

async function pollRobot() {
  try {
    drawRobot(await getJSON(`/api/robot?since=${robot.since}`));
  } catch (e) {
    $("robot-msg").textContent = `robot: ${e.message}`;
  }
  setTimeout(pollRobot, ROBOT_POLL_MS);
}

async function command(name) {
  const msg = $("robot-msg");
  msg.className = "muted";
  msg.textContent = `${name.toUpperCase()} ...`;
  try {
    const r = await getJSON(`/api/robot/${name}`, { method: "POST" });
    if (r.ok) {
      msg.textContent = `${name.toUpperCase()} done: state ${r.run_state}`;
    } else {
      msg.className = "error";
      msg.textContent = r.error;
    }
  } catch (e) {
    msg.className = "error";
    msg.textContent = `${name.toUpperCase()} failed: ${e.message}`;
  }
}

// ---- start ---------------------------------------------------------------------------------

async function main() {
  const ov = await getJSON("/api/overview");
  if (ov.runs_dir !== null) {
    $("runs-section").hidden = false;
    const sel = $("run-select");
    for (const r of ov.runs) sel.appendChild(el("option", r === "." ? ov.runs_dir : r)).value = r;
    if (!ov.runs.length) $("run-updated").textContent = `no run directory (with log.jsonl) in ${ov.runs_dir} yet`;
    const want = new URLSearchParams(location.search).get("run");
    run.name = want !== null ? want : (ov.runs.length ? ov.runs[ov.runs.length - 1] : null);
    if (run.name !== null) sel.value = run.name;
    sel.addEventListener("change", () => { run.name = sel.value; run.gif = null; });
    pollRun();
  }
  if (ov.robot !== null) {
    $("robot-section").hidden = false;
    for (const name of ["start", "stop", "estop"]) {
      $(`btn-${name}`).addEventListener("click", () => command(name));
    }
    pollRobot();
  }
}

main().catch((e) => { $("conn").textContent = `dashboard: ${e.message}`; });
