// dumbdrone fleet console: live fleet table, setpoint and fleet controls, plots, 3D view.
// Telemetry and events come over the websocket /api/ws (docs/API.md); commands go over REST.
// Snapshot rows are read as `drone.<field>` and events as `event.<field>`: a test checks every
// such name against the server's schema, so keep to those two names.
import { $, api, apiToken, askToken, banner, command, DEG, degrees, fixed, setConnection, toast } from "./ui.js";
import { AttitudePlots } from "./plots.js";
import { NetworkPanel } from "./network.js";

const RENDER_INTERVAL_MS = 100;
const MAX_EVENTS = 60;

const state = {
drones: new Map(),   // id -> latest snapshot row
order: [],           // ids in the server's order
selected: null,      // selected drone id
tS: null,            // server time of the newest snapshot
frames: [],          // arrival times (ms) of recent frames, for the update rate
dirty: false,
viewUrl: null,
};
let plots = null;
let network = null;

// ---------- websocket ----------
let socket = null;
let retryMs = 500;
let lastFrameMs = 0;

let opened = false;

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  setConnection("connecting", "connecting…");
  const token = apiToken();
  const query = token ? `?token=${encodeURIComponent(token)}` : "";
  socket = new WebSocket(`${scheme}://${location.host}/api/ws${query}`);
  opened = false;
  socket.addEventListener("open", () => {
    opened = true;
    retryMs = 500;
    banner("");
    setConnection("up", "live");
  });
  socket.addEventListener("message", (message) => {
    let data;
    try { data = JSON.parse(message.data); } catch (error) { return; }
    if (data.type === "snapshot") onSnapshot(data);
    else if (data.type === "event") onEvent(data);
    else if (data.error) toast(`command rejected: ${data.error}`);
  });
  socket.addEventListener("close", () => {
    if (!opened) refusedToken();
    setConnection("down", "disconnected");
    banner(`Connection to the server lost — reconnecting in ${(retryMs / 1000).toFixed(1)} s…`);
    setTimeout(connect, retryMs);
    retryMs = Math.min(retryMs * 2, 5000);
  });
}

// A socket refused before it opened: ask for a token if the server wants one we lack.
async function refusedToken() {
  try {
    const health = await api("GET", "/api/health");
    if (health && health.api_token_required) askToken();
  } catch (error) { /* the server is down: the retry will tell */ }
}

function rowsOf(frame) {
  const columns = frame.drones;
  const names = Object.keys(columns);
  const rows = [];
  for (let index = 0; index < frame.count; index += 1) {
    const drone = {};
    for (const name of names) drone[name] = columns[name][index];
    rows.push(drone);
  }
  return rows;
}

function onSnapshot(frame) {
  const rows = rowsOf(frame);
  state.drones = new Map(rows.map((drone) => [drone.id, drone]));
  state.order = rows.map((drone) => drone.id);
  state.tS = frame.t_s;
  const now = performance.now();
  lastFrameMs = now;
  state.frames.push(now);
  while (state.frames.length && now - state.frames[0] > 2000) state.frames.shift();
  if (state.selected === null && rows.length) select(rows[0].id);
  if (plots && state.selected !== null) plots.record(state.drones.get(state.selected), state.tS);
  state.dirty = true;
}

function onEvent(event) {
  const item = document.createElement("li");
  const who = event.drone === null ? "fleet" : `drone ${event.drone}`;
  item.className = `event event-${event.kind}`;
  item.innerHTML = `<span class="event-time"></span><span class="event-kind"></span><span class="event-text"></span>`;
  item.children[0].textContent = fixed(event.t_s, 1);
  item.children[1].textContent = event.kind.replace("_", " ");
  item.children[2].textContent = event.detail ? `${who}: ${event.detail}` : who;
  const list = $("events");
  $("events-empty").hidden = true;
  list.prepend(item);
  while (list.children.length > MAX_EVENTS) list.lastChild.remove();
  if (event.kind === "lost" || event.kind === "low_battery" || event.kind === "rejected") {
    toast(`${who}: ${event.kind.replace("_", " ")}${event.detail ? ` (${event.detail})` : ""}`, "warn");
  }
}

// ---------- fleet table ----------
const rowNodes = new Map();

function makeRow(id) {
  const tr = document.createElement("tr");
  tr.dataset.droneId = String(id);
  tr.innerHTML = `<td class="num id"></td><td><span class="badge mode"></span></td>
    <td class="num alt"></td><td class="num yaw"></td><td class="num pitch"></td><td class="num roll"></td>
    <td><div class="battery"><div class="battery-fill"></div><span class="battery-text"></span></div></td>
    <td class="num loss"></td><td class="num rtt"></td><td class="num seen"></td>`;
  tr.addEventListener("click", () => select(id));
  return tr;
}

function setText(node, text) {
  if (node.textContent !== text) node.textContent = text;
}

function fillRow(tr, drone) {
  const cells = tr.children;
  setText(cells[0], String(drone.id));
  const mode = cells[1].firstChild;
  setText(mode, drone.low_battery && drone.mode !== "landed" ? `${drone.mode} · low batt` : drone.mode);
  mode.className = `badge mode mode-${drone.mode}`;
  setText(cells[2], fixed(drone.altitude_m, 2));
  setText(cells[3], degrees(drone.yaw_rad));
  setText(cells[4], degrees(drone.pitch_rad));
  setText(cells[5], degrees(drone.roll_rad));
  const battery = drone.battery_pct;
  const fill = cells[6].querySelector(".battery-fill");
  const level = battery === null ? 0 : Math.max(0, Math.min(100, battery));
  fill.style.width = `${level}%`;
  fill.className = `battery-fill ${level < 20 ? "low" : level < 40 ? "mid" : "ok"}`;
  setText(cells[6].querySelector(".battery-text"), battery === null ? "–" : `${battery.toFixed(0)} %`);
  setText(cells[7], fixed(drone.loss_pct, 1));
  setText(cells[8], fixed(drone.rtt_ms, 1));
  setText(cells[9], fixed(drone.last_seen_s, 1));
  tr.classList.toggle("stale", drone.mode === "lost" || drone.mode === "disconnected");
  tr.classList.toggle("selected", drone.id === state.selected);
}

function renderTable() {
  const body = document.querySelector("#fleet-table tbody");
  for (const [id, tr] of rowNodes) {
    if (!state.drones.has(id)) { tr.remove(); rowNodes.delete(id); }
  }
  let previous = null;
  for (const id of state.order) {
    let tr = rowNodes.get(id);
    if (!tr) { tr = makeRow(id); rowNodes.set(id, tr); }
    fillRow(tr, state.drones.get(id));
    const expected = previous ? previous.nextSibling : body.firstChild;
    if (expected !== tr) body.insertBefore(tr, expected);
    previous = tr;
  }
  $("fleet-empty").hidden = state.order.length > 0;
}

function renderSummary() {
  let flying = 0;
  let lost = 0;
  for (const drone of state.drones.values()) {
    if (drone.mode === "flying" || drone.mode === "landing" || drone.mode === "emergency") flying += 1;
    if (drone.mode === "lost") lost += 1;
  }
  $("stat-drones").textContent = String(state.drones.size);
  $("stat-flying").textContent = String(flying);
  $("stat-lost").textContent = String(lost);
  $("stat-time").textContent = state.tS === null ? "–" : `${state.tS.toFixed(1)} s`;
  const spanS = state.frames.length > 1 ? (state.frames[state.frames.length - 1] - state.frames[0]) / 1000 : 0;
  $("stat-rate").textContent = spanS > 0 ? `${((state.frames.length - 1) / spanS).toFixed(0)} Hz` : "–";
  if (socket && socket.readyState === WebSocket.OPEN) {
    if (performance.now() - lastFrameMs > 3000) setConnection("stale", "no updates");
    else setConnection("up", "live");
  }
}

// ---------- selected drone ----------
const SETPOINT_INPUTS = [
  // [input id, wire name, snapshot setpoint field, to wire, from wire]
  ["sp-altitude", "altitude_m", "setpoint_altitude_m", (v) => v, (v) => v],
  ["sp-yaw", "yaw_rad", "setpoint_yaw_rad", (v) => v / DEG, (v) => v * DEG],
  ["sp-pitch", "pitch_rad", "setpoint_pitch_rad", (v) => v / DEG, (v) => v * DEG],
  ["sp-roll", "roll_rad", "setpoint_roll_rad", (v) => v / DEG, (v) => v * DEG],
  ["sp-x", "x_m", "setpoint_x_m", (v) => v, (v) => v],
  ["sp-z", "z_m", "setpoint_z_m", (v) => v, (v) => v],
];
const edited = new Set();

function select(id) {
  if (state.selected === id) return;
  state.selected = id;
  edited.clear();
  if (plots) plots.reset();
  for (const tr of rowNodes.values()) tr.classList.toggle("selected", tr.dataset.droneId === String(id));
  state.dirty = true;
  if (state.viewUrl) {
    api("PUT", "/api/view/follow", { drone_id: id }).catch((error) => toast(`3D view: ${error.message}`, "warn"));
  }
  if (network) network.show();
}

function renderDrone() {
  const drone = state.selected === null ? null : state.drones.get(state.selected);
  const title = $("drone-title");
  const badge = $("drone-mode");
  const controls = document.querySelectorAll("#setpoint-form input, #setpoint-form button");
  if (!drone) {
    title.textContent = state.selected === null ? "No drone selected" : `Drone ${state.selected} (gone)`;
    badge.textContent = "";
    badge.className = "badge";
    controls.forEach((node) => { node.disabled = true; });
    return;
  }
  controls.forEach((node) => { node.disabled = false; });
  setText(title, `Drone ${drone.id} · ${drone.airframe}`);
  setText(badge, drone.mode);
  badge.className = `badge mode-${drone.mode}`;
  for (const [inputId, , field, , fromWire] of SETPOINT_INPUTS) {
    const input = $(inputId);
    if (edited.has(inputId) || document.activeElement === input) continue;
    const value = drone[field];
    const shown = value === null || value === undefined ? "" : String(Number(fromWire(value).toFixed(2)));
    if (input.value !== shown) input.value = shown;
  }
  $("hold-note").textContent = drone.hold_position
    ? "Holding position x/z: setting pitch or roll releases the hold."
    : "Flying on pitch/roll: setting x or z holds position again.";
}

async function applySetpoint(submit) {
  submit.preventDefault();
  if (state.selected === null) return;
  const body = {};
  for (const [inputId, name, , toWire] of SETPOINT_INPUTS) {
    if (!edited.has(inputId)) continue;
    const raw = $(inputId).value.trim();
    if (raw === "") continue;
    const value = Number(raw);
    if (!Number.isFinite(value)) { toast(`${name}: not a number`); return; }
    body[name] = toWire(value);
  }
  if (Object.keys(body).length === 0) { toast("Change a setpoint first", "warn"); return; }
  const id = state.selected;
  const answer = await command(`Drone ${id} setpoint`, "PUT", `/api/drones/${id}/setpoint`, body);
  if (answer) edited.clear();
}

// ---------- 3D view ----------
async function loadView() {
  try {
    const view = await api("GET", "/api/view");
    state.viewUrl = view.url;
  } catch (error) {
    state.viewUrl = null;
  }
  const holder = $("view-frame");
  const link = $("view-link");
  if (!state.viewUrl) { $("view-off").hidden = false; link.hidden = true; return; }
  $("view-off").hidden = true;
  const iframe = document.createElement("iframe");
  iframe.src = state.viewUrl;
  iframe.title = "3D view of the fleet";
  holder.appendChild(iframe);
  link.href = state.viewUrl;
  link.hidden = false;
  if (state.selected !== null) api("PUT", "/api/view/follow", { drone_id: state.selected }).catch(() => {});
}

// ---------- wiring ----------
function render() {
  if (state.dirty) {
    state.dirty = false;
    renderTable();
    renderDrone();
    if (plots) plots.render(state.selected);
  }
  renderSummary();
}

function wire() {
  $("setpoint-form").addEventListener("submit", applySetpoint);
  for (const [inputId] of SETPOINT_INPUTS) $(inputId).addEventListener("input", () => edited.add(inputId));
  $("drone-takeoff").addEventListener("click", () => {
    if (state.selected !== null) command(`Drone ${state.selected} take-off`, "POST", `/api/drones/${state.selected}/takeoff`);
  });
  $("drone-land").addEventListener("click", () => {
    if (state.selected !== null) command(`Drone ${state.selected} land`, "POST", `/api/drones/${state.selected}/land`);
  });
  $("fleet-takeoff").addEventListener("click", () => command("Fleet take-off", "POST", "/api/fleet/takeoff"));
  $("fleet-land").addEventListener("click", () => command("Fleet land", "POST", "/api/fleet/land"));
}

wire();
plots = new AttitudePlots();
network = new NetworkPanel(() => state.selected);
renderDrone();
network.load();
loadView();
connect();
setInterval(render, RENDER_INTERVAL_MS);
