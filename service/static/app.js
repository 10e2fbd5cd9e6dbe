// FeedNav operator view. Vanilla JS, no dependencies: EventSource on /stream, canvas plots.
"use strict";

const HISTORY_S = 300;          // plot window, seconds
const HISTORY_STEP_S = 0.2;     // about one stored point per body per 0.2 s (<= 2000 points)
const STALE_AFTER_S = 3.0;      // no message this long: show "disconnected" and reconnect
const BODIES = ["cabin", "stewart"];
const MODES = {
  gnss_ins: ["good", "●", "GNSS/INS"],
  ts_ins: ["good", "●", "TS/INS"],
  kinematic: ["warn", "◆", "KINEMATIC"],
  ins_only: ["warn", "▲", "INS ONLY"],
  aligning: ["info", "◌", "ALIGNING"],
  invalid: ["bad", "✖", "INVALID"],
};
const KIND_NAMES = { imu: "SINS", gnss: "GNSS", total_station: "total stn", weather: "weather", actuators: "encoders" };
const SECRET_KEY = /(^|_)(api_key|secret|password|passwd|token|credentials?)$/i;

const state = {
  es: null,
  lastMessage: 0,       // performance.now() of the last message
  connected: false,
  config: null,
  sensorNames: "",
  history: { cabin: [], stewart: [] },
  lastHist: { cabin: -Infinity, stewart: -Infinity },
  messages: 0,
  sinceConnect: 0,
  lastPose: { cabin: null, stewart: null },
  pending: null,
  retryTimer: null,
  snapT: null,
};

function $(sel, root) { return (root || document).querySelector(sel); }
function setText(el, text) { if (el && el.textContent !== text) el.textContent = text; }
function fin(v) { return typeof v === "number" && Number.isFinite(v); }
function fmt(v, digits, width) {
  const s = fin(v) ? v.toFixed(digits) : "—";
  return width ? s.padStart(width) : s;
}
function duration(s) {
  if (!fin(s) || s < 0) return "—";
  s = Math.floor(s);
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${String(s % 60).padStart(2, "0")} s`;
  const h = Math.floor(s / 3600);
  if (h < 48) return `${h} h ${String(Math.floor((s % 3600) / 60)).padStart(2, "0")} min`;
  return `${Math.floor(h / 24)} d ${h % 24} h`;
}
function utc(t) {
  if (!fin(t)) return "—";
  return new Date(t * 1000).toISOString().replace("T", " ").slice(0, 21);
}
function setBadge(el, kind, icon, text) {
  if (!el) return;
  const cls = `badge${el.classList.contains("mode") ? " mode" : ""} state-${kind}`;
  if (el.className !== cls) el.className = cls;
  setText($(".icon", el), icon);
  setText($(".text", el), text);
}

// ---- connection -------------------------------------------------------------------------

function connect() {
  if (state.retryTimer) { clearTimeout(state.retryTimer); state.retryTimer = null; }
  if (state.es) state.es.close();
  const es = new EventSource("/stream");
  state.es = es;
  state.sinceConnect = 0;
  es.onopen = () => { state.lastMessage = performance.now(); state.sinceConnect = 0; };
  es.onmessage = (ev) => {
    state.lastMessage = performance.now();
    let snap;
    try { snap = JSON.parse(ev.data); } catch (e) { return; }
    setConnected(true);
    state.messages += 1;
    state.sinceConnect += 1;
    if (document.hidden) { keep(snap); return; } // a background tab only keeps its history
    render(snap);
  };
  es.addEventListener("config", (ev) => {
    try { state.config = JSON.parse(ev.data); } catch (e) { return; }
    renderConfig(state.config);
  });
  es.addEventListener("history", (ev) => {
    try { seedHistory(JSON.parse(ev.data)); } catch (e) { /* ignore a bad history */ }
  });
  es.addEventListener("bye", () => { setConnected(false, "SERVICE STOPPING"); });
  es.onerror = () => {
    setConnected(false);
    // EventSource retries network errors itself; a refused stream (503) closes it for good.
    if (es.readyState === EventSource.CLOSED) scheduleReconnect(3000);
  };
}

function scheduleReconnect(ms) {
  if (!state.retryTimer) state.retryTimer = setTimeout(connect, ms);
}

function setConnected(ok, why) {
  state.connected = ok;
  document.body.classList.toggle("stale", !ok);
  const el = $("#conn");
  if (ok) {
    setBadge(el, "good", "●", "LIVE");
  } else {
    const age = state.lastMessage ? (performance.now() - state.lastMessage) / 1000 : NaN;
    const since = fin(age) && state.messages ? ` ${duration(age)}` : "";
    setBadge(el, "bad", "✖", `${why || "DISCONNECTED"}${since} · retrying`);
  }
}

setInterval(() => {
  const age = (performance.now() - state.lastMessage) / 1000;
  if (state.connected && age > STALE_AFTER_S) {
    setConnected(false);
    connect(); // a half-open connection never errors: start again
  } else if (!state.connected) {
    setConnected(false);
  }
}, 1000);

// ---- rendering --------------------------------------------------------------------------

function navigatorOf(health, body) {
  const navs = (health && health.navigators) || [];
  return navs.find((n) => n.body === body) || null;
}

function keep(snap) {
  state.pending = snap;
  if (snap.history && state.sinceConnect === 1) seedHistory(snap.history);
  for (const body of BODIES) { const pose = (snap.poses || {})[body]; if (pose) remember(body, pose); }
}

document.addEventListener("visibilitychange", () => {
  if (!document.hidden && state.pending) { const snap = state.pending; state.pending = null; render(snap); }
});

function render(snap) {
  const health = snap.health || {};
  const t = fin(snap.t) ? snap.t : health.t;
  state.snapT = t;
  setText($("#instance"), health.instance || "—");
  setText($("#uptime"), duration(health.uptime_s));
  setText($("#clock"), utc(t));
  if (health.ready === true) setBadge($("#ready"), "good", "✔", "READY");
  else if (health.ready === false) setBadge($("#ready"), "bad", "✖", "NOT READY");
  else setBadge($("#ready"), "none", "?", "NO HEALTH");

  if (snap.history && state.sinceConnect === 1) seedHistory(snap.history);
  for (const body of BODIES) {
    const pose = (snap.poses || {})[body] || null;
    renderBody(body, pose, navigatorOf(health, body), t);
    if (pose) { remember(body, pose); state.lastPose[body] = pose; }
    drawPlot(body);
  }
  renderSensors(health.sensors || []);
  renderZenoh(health.zenoh || {});
  renderProblems(health.problems || []);
  if (snap.config && !state.config) { state.config = snap.config; renderConfig(snap.config); }
}

function renderBody(body, pose, nav, t) {
  const card = $(`#card-${body}`);
  const mode = (pose && pose.mode) || (nav && nav.mode) || null;
  const [kind, icon, text] = MODES[mode] || ["none", "—", mode ? mode.toUpperCase() : "NO POSE"];
  setBadge($(".mode", card), kind, icon, pose || !mode ? text : `${text} (no pose)`);
  card.dataset.mode = mode || "";
  const since = nav && fin(nav.mode_since) && fin(t) ? t - nav.mode_since : NaN;
  setText($(".mode-since", card), duration(since));

  const cell = (k) => $(`[data-k="${k}"]`, card);
  const p = pose ? pose.position : {};
  const a = pose ? pose.attitude : {};
  const sp = pose ? pose.sigma_position : (nav && nav.sigma_position_m ? {x: nav.sigma_position_m[0], y: nav.sigma_position_m[1], z: nav.sigma_position_m[2]} : {});
  const sa = pose ? pose.sigma_attitude : (nav && nav.sigma_attitude_deg ? {yaw: nav.sigma_attitude_deg[0], pitch: nav.sigma_attitude_deg[1], roll: nav.sigma_attitude_deg[2]} : {});
  for (const k of ["x", "y", "z"]) {
    setText(cell(k), fmt(p[k], 4, 11) + " m");
    setText(cell("s" + k), fmt(fin(sp[k]) ? sp[k] * 1000 : NaN, 1, 6) + " mm");
  }
  for (const k of ["yaw", "pitch", "roll"]) {
    setText(cell(k), fmt(a[k], 4, 11) + " °");
    setText(cell("s" + k), fmt(sa[k], 3, 6) + " °");
  }
  const sources = (pose && pose.sources) || (nav && nav.sources) || [];
  setText($(".sources", card), sources.length ? sources.join(" ") : "none");
  $(".sources", card).title = sources.join(" ");
  setText($(".aiding", card), pose && fin(pose.aiding_age) ? `${pose.aiding_age.toFixed(2)} s` : "—");
  setText($(".seq", card), pose ? String(pose.seq) : "—");
  setText($(".resets", card), nav ? String(nav.resets || 0) : "—");
}

function rowState(s) {
  if (!s.connected || s.ok === false) return "bad";
  if (s.problem) return "warn";
  if (fin(s.rate_hz) && fin(s.nominal_rate_hz) && s.nominal_rate_hz > 0 && s.rate_hz < 0.8 * s.nominal_rate_hz) return "warn";
  return "good";
}

function renderSensors(sensors) {
  const tbody = $("#sensors tbody");
  const names = sensors.map((s) => s.name).join("\n");
  if (names !== state.sensorNames) {
    state.sensorNames = names;
    tbody.textContent = "";
    for (const s of sensors) {
      const tr = document.createElement("tr");
      tr.dataset.sensor = s.name;
      for (const c of ["status", "name", "kind", "state", "rate", "age", "frames", "bad", "outliers", "problem"]) {
        const td = document.createElement("td");
        td.className = c;
        if (["rate", "age", "frames", "outliers"].includes(c)) td.classList.add("num");
        tr.appendChild(td);
      }
      tbody.appendChild(tr);
    }
  }
  sensors.forEach((s, i) => {
    const tr = tbody.children[i];
    const st = rowState(s);
    const cls = `row-${st}`;
    if (tr.className !== cls) tr.className = cls;
    tr.dataset.ok = st === "bad" ? "false" : "true";
    const td = (c) => tr.querySelector(`td.${c}`);
    setText(td("status"), st === "bad" ? "✖ FAIL" : st === "warn" ? "▲ WARN" : "✔ OK");
    setText(td("name"), s.name);
    setText(td("kind"), KIND_NAMES[s.kind] || s.kind);
    td("kind").title = s.body ? `${s.kind} on the ${s.body}` : s.kind;
    setText(td("state"), s.connected ? (s.state || "connected") : `✖ ${s.state || "down"}`);
    const rate = fin(s.rate_hz) ? s.rate_hz.toFixed(1) : "—";
    const nom = fin(s.nominal_rate_hz) ? s.nominal_rate_hz.toFixed(1) : "—";
    setText(td("rate"), `${rate.padStart(6)} / ${nom}`);
    setText(td("age"), fin(s.last_sample_age) ? `${s.last_sample_age.toFixed(s.last_sample_age < 10 ? 2 : 0)} s` : "never");
    setText(td("frames"), String(s.frames || 0));
    const bad = Object.entries(s.bad_frames || {}).filter(([, n]) => n > 0).map(([r, n]) => `${r} ${n}`);
    setText(td("bad"), bad.length ? bad.join(", ") : "0");
    td("bad").title = bad.join("\n");
    setText(td("outliers"), String(s.rejected_outliers || 0));
    setText(td("problem"), s.problem || "");
    td("problem").title = s.problem || "";
  });
}

const ZENOH_FIRST = ["mode", "open", "zid", "peers", "routers", "controllers", "matching", "liveliness", "published", "last_error"];

function zenohValue(v) {
  if (v === null || v === undefined) return "none";
  if (v === true) return "yes";
  if (v === false) return "no";
  if (Array.isArray(v)) return v.length ? `${v.length}: ${v.map((x) => (typeof x === "object" ? JSON.stringify(x) : String(x))).join(", ")}` : "none";
  if (typeof v === "object") {
    const e = Object.entries(v);
    const one = (x) => (x === true ? "yes" : x === false ? "no" : typeof x === "object" ? JSON.stringify(x) : x);
    return e.length ? e.map(([k, x]) => `${k} ${one(x)}`).join(", ") : "none";
  }
  return String(v);
}

function renderZenoh(z) {
  const dl = $("#zenoh");
  const keys = Object.keys(z);
  const rank = (k) => { const i = ZENOH_FIRST.findIndex((f) => k === f || k.startsWith(f)); return i < 0 ? 99 : i; };
  keys.sort((a, b) => rank(a) - rank(b));
  const rows = keys.length ? keys.map((k) => [k.replace(/_/g, " "), zenohValue(z[k]), k]) : [["status", "no Zenoh information", ""]];
  const key = JSON.stringify(rows);
  if (dl.dataset.key === key) return;
  dl.dataset.key = key;
  dl.textContent = "";
  for (const [k, text, raw] of rows) {
    const dt = document.createElement("dt"); dt.textContent = k;
    const dd = document.createElement("dd"); dd.textContent = text; dd.title = text;
    if ((raw === "open" || raw === "liveliness") && text === "no") dd.className = "bad";
    if (raw === "last_error" && text !== "none") dd.className = "bad";
    dl.append(dt, dd);
  }
}

function renderProblems(problems) {
  const ul = $("#problems");
  const key = JSON.stringify(problems);
  if (ul.dataset.key === key) return;
  ul.dataset.key = key;
  ul.textContent = "";
  if (!problems.length) {
    const li = document.createElement("li"); li.className = "none"; li.textContent = "none"; ul.appendChild(li);
  }
  for (const p of problems) {
    const li = document.createElement("li"); li.className = "bad"; li.textContent = `✖ ${p}`; ul.appendChild(li);
  }
}

function hideSecrets(v) {
  if (Array.isArray(v)) return v.map(hideSecrets);
  if (v && typeof v === "object") {
    const out = {};
    for (const [k, x] of Object.entries(v)) out[k] = SECRET_KEY.test(k) && x !== null && x !== "" ? "********" : hideSecrets(x);
    return out;
  }
  return v;
}

function renderConfig(cfg) {
  setText($("#config"), JSON.stringify(hideSecrets(cfg), null, 2));
}

// ---- history and plots ------------------------------------------------------------------

function remember(body, pose) {
  // 25 % slack: poses 0.2 s apart with jitter must not lose every other point
  if (!fin(pose.t) || pose.t - state.lastHist[body] < 0.75 * HISTORY_STEP_S) return;
  if (pose.t < state.lastHist[body]) state.history[body].length = 0; // time went back: restart
  state.lastHist[body] = pose.t;
  const p = pose.position, a = pose.attitude, sp = pose.sigma_position, sa = pose.sigma_attitude;
  const h = state.history[body];
  h.push([pose.t, p.x, p.y, p.z, a.yaw, a.pitch, a.roll, sp.x * 1000, sp.y * 1000, sp.z * 1000, sa.yaw, sa.pitch, sa.roll]);
  const cutoff = pose.t - HISTORY_S;
  let drop = 0;
  while (drop < h.length && h[drop][0] < cutoff) drop += 1;
  if (drop) h.splice(0, drop);
  const cap = Math.ceil(HISTORY_S / (0.75 * HISTORY_STEP_S));
  if (h.length > cap) h.splice(0, h.length - cap);
}

function seedHistory(history) {
  for (const body of BODIES) {
    const list = history[body];
    if (Array.isArray(list)) for (const pose of list) if (pose && pose.position) remember(body, pose);
  }
}

// rows: [label, unit, [column indexes], digits, log scale]; sigmas span decades (alignment)
const PLOT_ROWS = [
  ["X", "m", [1], 4, false], ["Y", "m", [2], 4, false], ["Z", "m", [3], 4, false],
  ["yaw", "°", [4], 4, false], ["pitch", "°", [5], 4, false], ["roll", "°", [6], 4, false],
  ["σ pos x y z", "mm log", [7, 8, 9], 1, true], ["σ att y p r", "° log", [10, 11, 12], 3, true],
];
const WINDOWS_S = [60, 120, 300];
const LINE_STYLES = [["#58a6ff", []], ["#f0883e", [8, 4]], ["#d2a8ff", [2, 3]]];

function drawPlot(body) {
  const canvas = $(`#card-${body} canvas.plot`);
  if (!canvas) return;
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
  const hgt = Math.max(1, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== hgt) { canvas.width = w; canvas.height = hgt; }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const W = canvas.clientWidth, H = canvas.clientHeight;
  ctx.clearRect(0, 0, W, H);
  const data = state.history[body];
  const left = 92, right = 112, top = 4, bottom = 16;
  const rowH = (H - top - bottom) / PLOT_ROWS.length;
  const tEnd = data.length ? data[data.length - 1][0] : 0;
  const span = data.length ? tEnd - data[0][0] : 0;
  const windowS = WINDOWS_S.find((w) => w >= span) || HISTORY_S;
  const tStart = tEnd - windowS;
  const xOf = (t) => left + ((t - tStart) / windowS) * (W - left - right);
  ctx.font = "12px DejaVu Sans Mono, monospace";
  ctx.textBaseline = "middle";
  PLOT_ROWS.forEach(([label, unit, cols, digits, log], r) => {
    const tr = log ? (v) => (v > 0 ? Math.log10(v) : NaN) : (v) => v;
    const y0 = top + r * rowH, y1 = y0 + rowH;
    ctx.strokeStyle = "#30363d"; ctx.lineWidth = 1; ctx.setLineDash([]);
    ctx.beginPath(); ctx.moveTo(left, y1 - 0.5); ctx.lineTo(W - right, y1 - 0.5); ctx.stroke();
    ctx.fillStyle = "#8b949e"; ctx.textAlign = "left";
    ctx.fillText(`${label}`, 4, y0 + rowH * 0.35);
    ctx.fillText(unit, 4, y0 + rowH * 0.72);
    if (!data.length) return;
    let lo = Infinity, hi = -Infinity;
    let vlo = Infinity, vhi = -Infinity;
    for (const row of data) for (const c of cols) {
      const raw = row[c], v = tr(raw);
      if (fin(v)) { if (v < lo) lo = v; if (v > hi) hi = v; if (raw < vlo) vlo = raw; if (raw > vhi) vhi = raw; }
    }
    if (!fin(lo)) return;
    const span0 = vhi - vlo;
    const pad = span0 > 0 ? span0 * 0.08 : Math.max(Math.abs(hi) * 1e-6, 1e-6);
    lo -= pad; hi += pad;
    const yOf = (v) => y1 - 2 - ((v - lo) / (hi - lo)) * (rowH - 4);
    cols.forEach((c, i) => {
      const [colour, dash] = LINE_STYLES[i % LINE_STYLES.length];
      ctx.strokeStyle = colour; ctx.setLineDash(dash); ctx.lineWidth = 1.5;
      ctx.beginPath();
      let pen = false, prevT = null;
      for (const row of data) {
        const v = tr(row[c]);
        if (!fin(v) || (prevT !== null && row[0] - prevT > 5 * HISTORY_STEP_S + 1)) { pen = false; }
        if (fin(v)) {
          const x = xOf(row[0]), y = yOf(v);
          if (pen) ctx.lineTo(x, y); else ctx.moveTo(x, y);
          pen = true;
        }
        prevT = row[0];
      }
      ctx.stroke();
    });
    ctx.setLineDash([]);
    const last = data[data.length - 1];
    ctx.fillStyle = "#e6edf3"; ctx.textAlign = "left";
    ctx.fillText(fmt(last[cols[0]], digits), W - right + 6, y0 + rowH * 0.35);
    ctx.fillStyle = "#8b949e";
    ctx.fillText(log ? `${fmt(vlo, digits)}…${fmt(vhi, digits)}` : `span ${fmt(span0, digits)}`, W - right + 6, y0 + rowH * 0.72);
  });
  ctx.fillStyle = "#8b949e"; ctx.textAlign = "center"; ctx.textBaseline = "alphabetic";
  const ticks = W - left - right > 420 ? 5 : 2;
  for (let k = 0; k <= ticks; k += 1) {
    const ago = (windowS * (ticks - k)) / ticks;
    const text = k === ticks ? "now" : ago >= 60 ? `−${+(ago / 60).toFixed(1)} min` : `−${Math.round(ago)} s`;
    ctx.fillText(text, xOf(tEnd - ago), H - 3);
  }
}

// the body cards, made from the one template of index.html in front of it
function makeCards() {
  const tpl = $("#body-card-template");
  for (const [body, title, plot] of [["cabin", "Feed cabin", "cabin"], ["stewart", "Stewart platform", "Stewart"]]) {
    const card = tpl.content.firstElementChild.cloneNode(true);
    card.id = `card-${body}`;
    card.dataset.body = body;
    $("h2", card).textContent = title;
    $("canvas.plot", card).setAttribute("aria-label", `${plot} history plot`);
    tpl.before(card);
  }
}

makeCards();
window.addEventListener("resize", () => { for (const b of BODIES) drawPlot(b); });
connect();
