// Live map of a mission: everything arrives as {topic, message} over server-sent events.
"use strict";

const DEPTH_COLOURS = ["#6a3d9a", "#1f78b4", "#33a02c", "#ff7f00", "#e31a1c", "#b15928", "#a6cee3", "#fb9a99", "#cab2d6"];
const TRAIL = 60;
const state = { layout: null, vehicles: {}, tracks: [], trails: {}, plan: null, metrics: null, status: null, events: 0 };

const canvas = document.getElementById("map");
const ctx = canvas.getContext("2d");

function fitCanvas() {
  const side = Math.max(300, Math.min(window.innerWidth * 0.6, window.innerHeight - 100));
  canvas.width = canvas.height = Math.floor(side);
  render();
}
window.addEventListener("resize", fitCanvas);

function scale() {
  const L = state.layout;
  const s = Math.min((canvas.width - 20) / L.length, (canvas.height - 20) / L.width);
  return { s, ox: 10, oy: 10 + L.width * s };
}

function toScreen(x, y) {
  const { s, ox, oy } = scale();
  return [ox + x * s, oy - y * s];
}

// Cell of flat node index k (breadth-first: offset(d) + iy * 2^(d-1) + ix), as in gcs/model/quadtree.py.
function cell(k) {
  let d = 1, offset = 0;
  while (k >= offset + 4 ** (d - 1)) { offset += 4 ** (d - 1); d += 1; }
  const n = 2 ** (d - 1), local = k - offset, ix = local % n, iy = Math.floor(local / n);
  const w = state.layout.length / n, h = state.layout.width / n;
  return { d, x0: ix * w, y0: iy * h, x1: (ix + 1) * w, y1: (iy + 1) * h };
}

function drawGrid() {
  const L = state.layout;
  const deepest = Math.min(L.eps, 6);
  for (let d = deepest; d >= 1; d--) {
    const n = 2 ** (d - 1);
    ctx.strokeStyle = d === 1 ? "#333" : `rgba(0,0,0,${0.08 + 0.25 / d})`;
    ctx.lineWidth = d === 1 ? 2 : 1;
    ctx.beginPath();
    for (let i = 0; i <= n; i++) {
      let [x, y0] = toScreen((i * L.length) / n, 0), [, y1] = toScreen((i * L.length) / n, L.width);
      ctx.moveTo(x, y0); ctx.lineTo(x, y1);
      let [x0, y] = toScreen(0, (i * L.width) / n), [x1] = toScreen(L.length, (i * L.width) / n);
      ctx.moveTo(x0, y); ctx.lineTo(x1, y);
    }
    ctx.stroke();
  }
}

function drawFootprints() {
  for (const v of Object.values(state.vehicles)) {
    if (v.node === null || v.node === undefined) continue;
    const c = cell(v.node);
    const [x0, y0] = toScreen(c.x0, c.y1), [x1, y1] = toScreen(c.x1, c.y0);
    ctx.fillStyle = DEPTH_COLOURS[(c.d - 1) % DEPTH_COLOURS.length] + "55";
    ctx.strokeStyle = DEPTH_COLOURS[(c.d - 1) % DEPTH_COLOURS.length];
    ctx.lineWidth = 2;
    ctx.fillRect(x0, y0, x1 - x0, y1 - y0);
    ctx.strokeRect(x0, y0, x1 - x0, y1 - y0);
  }
}

function drawTracks() {
  const { s } = scale();
  for (const t of state.tracks) {
    const trail = state.trails[t.id] || [];
    ctx.strokeStyle = "#88888888"; ctx.lineWidth = 1; ctx.beginPath();
    trail.forEach(([x, y], i) => { const [px, py] = toScreen(x, y); i ? ctx.lineTo(px, py) : ctx.moveTo(px, py); });
    ctx.stroke();
    const [px, py] = toScreen(t.x, t.y);
    if (t.seen && t.position_std) {
      ctx.strokeStyle = "#d62728aa"; ctx.beginPath();
      ctx.arc(px, py, Math.max(3, 2 * t.position_std * s), 0, 2 * Math.PI); ctx.stroke();
    }
    ctx.fillStyle = t.seen ? "#d62728" : "#aaaaaa";
    ctx.beginPath(); ctx.arc(px, py, 4, 0, 2 * Math.PI); ctx.fill();
  }
}

function drawVehicles() {
  for (const v of Object.values(state.vehicles)) {
    if (v.x === null || v.y === null) continue;
    const [px, py] = toScreen(v.x, v.y);
    ctx.fillStyle = v.link === "lost" ? "#b00" : "#111";
    ctx.beginPath(); ctx.moveTo(px, py - 8); ctx.lineTo(px + 7, py + 6); ctx.lineTo(px - 7, py + 6); ctx.closePath(); ctx.fill();
    ctx.font = "12px sans-serif"; ctx.fillText(String(v.sysid), px + 9, py + 4);
  }
}

function fmt(x, digits = 0) { return x === null || x === undefined ? "–" : Number(x).toFixed(digits); }

// When the GCS sends it home for its battery (vehicle time), or its relief state when it is not in the plan.
function homeIn(v) {
  if (v.relief && v.relief !== "plan") return v.relief;
  if (v.return_in_s === null || v.return_in_s === undefined) return "–";
  const s = Math.round(v.return_in_s);
  return `${Math.floor(s / 60)}m${String(s % 60).padStart(2, "0")}s`;
}

function renderTable() {
  const body = document.querySelector("#vehicles tbody");
  body.innerHTML = "";
  for (const v of Object.values(state.vehicles).sort((a, b) => a.sysid - b.sysid)) {
    const row = document.createElement("tr");
    row.dataset.sysid = v.sysid;
    const cells = [v.sysid, v.mode, v.armed ? "yes" : "no", `${fmt(v.x)}, ${fmt(v.y)}, ${fmt(v.z)}`,
      v.node === null || v.node === undefined ? "–" : `${v.node} (${v.depth})`,
      v.battery === null || v.battery === undefined ? "–" : `${v.battery_source === "estimate" ? "~" : ""}${Math.round(100 * v.battery)}%`,
      homeIn(v), v.link,
      (v.routes || []).map((r) => `${r.link.split(" ")[0]}${r.live ? "" : "!"} ${Math.round(100 * r.loss)}%${r.best ? " *" : ""}`).join("  ") || "–",
      v.fence || "–", v.failsafe || "–"];
    cells.forEach((c, i) => { const td = document.createElement("td"); td.textContent = c; if (i === 7 && c === "lost") td.className = "lost"; row.appendChild(td); });
    body.appendChild(row);
  }
  const st = state.status, m = state.metrics;
  document.getElementById("summary").textContent =
    `${st ? st.state : "?"} · step ${st ? st.step : "?"}${st && st.steps ? "/" + st.steps : ""} · ` +
    `targets tracked ${state.tracks.filter((t) => t.seen).length}/${state.tracks.length} · ` +
    `believed g ${m ? m.g.toFixed(3) : "–"} · alpha ${st && st.alpha !== null ? st.alpha : "–"}`;
  document.getElementById("feed").textContent = `${state.events} updates received`;
}

function renderLegend() {
  const el = document.getElementById("legend");
  el.innerHTML = "";
  for (let d = 1; d <= state.layout.eps; d++) {
    const span = document.createElement("span");
    span.innerHTML = `<i style="background:${DEPTH_COLOURS[(d - 1) % DEPTH_COLOURS.length]}"></i>depth ${d}`;
    el.appendChild(span);
  }
}

function render() {
  if (!state.layout) return;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  drawGrid(); drawFootprints(); drawTracks(); drawVehicles(); renderTable();
}

function apply({ topic, message }) {
  state.events += 1;
  if (topic === "layout") { state.layout = message; renderLegend(); }
  else if (topic.startsWith("vehicles/")) state.vehicles[message.sysid] = message;
  else if (topic === "targets") {
    state.tracks = message.targets;
    for (const t of message.targets) {
      const trail = (state.trails[t.id] = state.trails[t.id] || []);
      trail.push([t.x, t.y]); if (trail.length > TRAIL) trail.shift();
    }
  } else if (topic === "plan") state.plan = message;
  else if (topic === "metrics") state.metrics = message;
  else if (topic === "status") state.status = message;
}

// Access: the bearer token (if the GCS has one) comes from the URL fragment, "#token=..." -- never sent to
// the server, removed from the address bar at once -- or from the token field; kept for this tab only.
const TOKEN_KEY = "gcs-live-map-token";
const access = document.getElementById("access");
const tokenField = document.getElementById("token");
(function takeTokenFromFragment() {
  const m = location.hash.match(/(?:^#|&)token=([^&]+)/);
  if (m) {
    sessionStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
})();
function token() { return sessionStorage.getItem(TOKEN_KEY) || ""; }
function authHeaders() { const t = token(); return t ? { Authorization: `Bearer ${t}` } : {}; }
let stream = null; // AbortController of the open event stream
tokenField.addEventListener("change", () => {
  sessionStorage.setItem(TOKEN_KEY, tokenField.value.trim());
  tokenField.value = "";
  if (stream) stream.abort(); // reconnect with the new token
});

let pending = false;
function onEvent(data) {
  apply(JSON.parse(data));
  if (!pending) { pending = true; setTimeout(() => { pending = false; render(); }, 30); }
}

// Server-sent events read with fetch(), not EventSource, which cannot send an Authorization header.
const delay = (ms) => new Promise((r) => setTimeout(r, ms));
async function streamEvents() {
  for (;;) {
    stream = new AbortController();
    try {
      const resp = await fetch("/events", { headers: authHeaders(), cache: "no-store", signal: stream.signal });
      if (resp.status === 401) {
        access.textContent = token() ? "the token was refused: enter the right one" : "viewing needs the token: enter it";
        await delay(2000);
        continue;
      }
      if (!resp.ok) {
        access.textContent = `event stream refused (${resp.status}: ${(await resp.json()).error}); retrying`;
        await delay(5000);
        continue;
      }
      access.textContent = token() ? "token set" : "";
      const reader = resp.body.getReader();
      const decoder = new TextDecoder();
      let buffer = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buffer += decoder.decode(value, { stream: true });
        let end;
        while ((end = buffer.indexOf("\n\n")) >= 0) {
          const chunk = buffer.slice(0, end);
          buffer = buffer.slice(end + 2);
          for (const line of chunk.split("\n")) if (line.startsWith("data: ")) onEvent(line.slice(6));
        }
      }
    } catch (err) {
      if (err.name !== "AbortError") access.textContent = `event stream lost (${err}); reconnecting`;
    }
    await delay(1000);
  }
}

// Operator commands: the same verbs and payloads as MQTT P/cmd/<verb>, answered with a CommandResult.
async function command(verb) {
  const body = verb === "set_alpha" ? { alpha: Number(document.getElementById("alpha").value) } : {};
  const out = document.getElementById("cmd-result");
  out.textContent = `${verb}: sent`;
  try {
    const resp = await fetch(`/api/cmd/${verb}`, {
      method: "POST", headers: { "Content-Type": "application/json", ...authHeaders() }, body: JSON.stringify(body),
    });
    const result = await resp.json();
    if (resp.status === 401) out.textContent = `${verb}: not authorised (${result.error})`;
    else out.textContent = result.ok ? `${verb}: ok` : `${verb}: ${result.error}`;
  } catch (err) {
    out.textContent = `${verb}: no answer (${err})`;
  }
}
for (const button of document.querySelectorAll("#controls button")) {
  button.addEventListener("click", () => command(button.dataset.verb));
}
window.liveMapState = state;
fitCanvas();
streamEvents();
