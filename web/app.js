// dumbdrone fleet console: live fleet table, setpoint and fleet controls, alerts, plots, 3D view.
// Telemetry and events come over the websocket /api/ws (docs/API.md); commands go over REST.
// Snapshot rows are read as `drone.<field>` and events as `event.<field>`: a test checks every
// such name against the server's schema, so keep to those two names.
import { $, banner, command, duration, fixed, reportCommandsTo, setConnection, toast } from "./ui.js";
import { Alerts } from "./alerts.js";
import { Link } from "./link.js";
import { NetworkPanel } from "./network.js";
import { CONFIRM_ALTITUDE_JUMP_M, SETPOINT_FIELDS, parseField, shown } from "./numbers.js";
import { AttitudePlots } from "./plots.js";
import { Selection } from "./selection.js";
import { FleetTable, isGone } from "./table.js";
import { View3D } from "./view.js";

const RENDER_INTERVAL_MS = 100;
const MAX_EVENTS = 60;
const AIRBORNE = new Set(["flying", "landing", "emergency"]);

const state = {
  drones: new Map(),        // id -> latest snapshot row
  order: [],                // ids in the server's order
  tS: null,                 // server time of the newest snapshot
  startedS: null,           // the server's start, on its clock (from the hello)
  airborneAtLoss: [],       // drones in the air when the link was lost
  lostWhileAirborne: new Set(),
  followed: null,           // the drone the 3D view followed when this page connected
  dirty: false,
};
const edited = new Set();
const alerts = new Alerts();
const view = new View3D();
const selection = new Selection(onSelection);
selection.live = () => state.order.filter((id) => !isGone(state.drones.get(id)));
const table = new FleetTable(selection);
let plots = null;
let network = null;

reportCommandsTo({ failed: (text) => alerts.raise("bad", text), partly: (text) => alerts.raise("warn", text) });

function onSelection(primaryChanged, fromView) {
  if (primaryChanged) {
    edited.clear();
    clearErrors();
    if (plots) plots.reset();
    if (fromView) view.following = selection.primary;
    else view.follow(selection.primary);
    if (network) network.show();
  }
  state.dirty = true;
}

// ---------- the link and what comes over it ----------
const link = new Link({
  hello(hello) {
    const restarted = state.startedS !== null && Math.abs(hello.started_s - state.startedS) > 0.001;
    state.startedS = hello.started_s;
    if (restarted) onRestart();
    state.followed = hello.following;
  },
  snapshot: onSnapshot,
  event: onEvent,
  follow(droneId) {
    if (droneId !== null && state.drones.has(droneId)) selection.only(droneId, true);
  },
  up(lostMs) {
    banner("");
    if (lostMs === null) return;
    alerts.raise("info", `Server connection back after ${duration(lostMs / 1000)}`, "server-back");
    view.reconnect(selection.primary);
  },
  down() {
    state.airborneAtLoss = state.order.filter((id) => AIRBORNE.has(state.drones.get(id).mode));
    alerts.raise("bad", "Server connection lost: the fleet shown is as it was then", "server-lost");
    view.state("server lost — reconnecting");
  },
});

function onRestart() {
  const flying = state.airborneAtLoss;
  state.airborneAtLoss = [];
  state.lostWhileAirborne.clear();
  const many = flying.length > 1;
  const text = flying.length
    ? `The server restarted: drone${many ? "s" : ""} ${flying.join(", ")} had no commands while it was ` +
      `down and ${many ? "were" : "was"} landed by ${many ? "their watchdogs" : "its watchdog"}; ` +
      "the fleet registers afresh"
    : "The server restarted: its uptime and the fleet start afresh";
  alerts.raise(flying.length ? "bad" : "warn", text, "server-restarted");
  state.drones = new Map();
  state.order = [];
  selection.prune(state.drones);
  state.dirty = true;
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
  selection.prune(state.drones);
  if (selection.primary === null && selection.ids.size === 0 && !selection.cleared) {
    // The drone the 3D view follows, else the first live one: a lost drone is never picked for you.
    const live = rows.filter((drone) => !isGone(drone));
    const followed = live.find((drone) => drone.id === state.followed);
    if (live.length) selection.only((followed || live[0]).id, Boolean(followed));
  }
  if (plots && selection.primary !== null) plots.record(state.drones.get(selection.primary), state.tS);
  state.dirty = true;
}

function alertFor(event, who) {
  const known = state.drones.get(event.drone);
  if (event.kind === "lost") {
    if (known && AIRBORNE.has(known.mode)) state.lostWhileAirborne.add(event.drone);
    alerts.raise("bad", `${who} lost: nothing heard from it for a second`, `lost-${event.drone}`);
  } else if (event.kind === "rejoined" && state.lostWhileAirborne.delete(event.drone)) {
    alerts.raise("warn", `${who} is back, on the ground: its watchdog landed it while it was lost`);
  } else if (event.kind === "low_battery") {
    const text = `${who} low battery (${event.detail}): it lands and takes no setpoint`;
    alerts.raise("warn", text, `battery-${event.drone}`);
  } else if (event.kind === "landed" && event.detail.startsWith("emergency")) {
    alerts.raise("warn", `${who} landed on low battery`);
  } else if (event.kind === "rejected") {
    alerts.raise("warn", `Registration refused: ${event.detail}`, `rejected-${event.detail}`);
  }
}

function onEvent(event) {
  const who = event.drone === null ? "fleet" : `Drone ${event.drone}`;
  alertFor(event, who);
  const item = document.createElement("li");
  item.className = `event event-${event.kind}`;
  item.innerHTML = `<span class="event-time"></span><span class="event-kind"></span><span class="event-text"></span>`;
  item.children[0].textContent = state.startedS === null ? "" : `${fixed(event.t_s - state.startedS, 1)} s`;
  item.children[1].textContent = event.kind.replace("_", " ");
  item.children[2].textContent = event.detail ? `${who}: ${event.detail}` : who;
  const list = $("events");
  $("events-empty").hidden = true;
  list.prepend(item);
  while (list.children.length > MAX_EVENTS) list.lastChild.remove();
}

// ---------- the selected drones ----------
function targets() {
  return selection.list.filter((id) => state.drones.has(id) && !isGone(state.drones.get(id)));
}

function renderDrone(linkStale) {
  const ids = selection.list;
  const drone = selection.primary === null ? null : state.drones.get(selection.primary);
  const live = targets();
  const gone = ids.filter((id) => state.drones.has(id) && isGone(state.drones.get(id)));
  const title = $("drone-title");
  const badge = $("drone-mode");
  if (ids.length > 1) title.textContent = `${ids.length} drones: ${ids.join(", ")}`;
  else if (drone) title.textContent = `Drone ${drone.id} · ${drone.airframe}`;
  else title.textContent = "No drone selected";
  badge.textContent = drone ? drone.mode : "";
  badge.className = drone ? `badge mode-${drone.mode}` : "badge";
  const suffix = live.length > 1 ? ` ${live.length}` : "";
  $("sp-apply").textContent = live.length > 1 ? `Apply to ${live.length}` : "Apply setpoint";
  $("drone-takeoff").textContent = `Take off${suffix}`;
  $("drone-land").textContent = `Land${suffix}`;
  const forget = $("drone-forget");
  forget.hidden = gone.length === 0;
  forget.textContent = gone.length > 1 ? `Forget ${gone.length}` : "Forget";
  document.querySelectorAll("#setpoint-form input, #sp-apply, #drone-takeoff, #drone-land")
    .forEach((node) => { node.disabled = live.length === 0; });
  $("drone-panel").classList.toggle("stale", linkStale || (drone !== null && drone !== undefined && isGone(drone)));
  if (!drone) { $("hold-note").textContent = ""; return; }
  for (const spec of SETPOINT_FIELDS) {
    const input = $(spec.input);
    if (edited.has(spec.input) || document.activeElement === input) continue;
    const value = drone[spec.field];
    const text = value === null || value === undefined ? "" : String(Number(shown(spec, value).toFixed(2)));
    if (input.value !== text) input.value = text;
  }
  $("hold-note").textContent = drone.hold_position
    ? "Holding position x/z: setting pitch or roll releases the hold."
    : "Flying on pitch/roll: setting x or z holds position again.";
}

function showError(spec, message) {
  $(`${spec.input}-error`).textContent = message || "";
  $(spec.input).classList.toggle("invalid", Boolean(message));
}

function clearErrors() {
  for (const spec of SETPOINT_FIELDS) showError(spec, "");
}

// The setpoint the form holds, in wire units, or null (with the reason shown) if any field is bad.
function formSetpoint() {
  const body = {};
  let firstError = null;
  for (const spec of SETPOINT_FIELDS) {
    if (!edited.has(spec.input)) continue;
    const parsed = parseField(spec, $(spec.input).value);
    showError(spec, parsed.error);
    if (parsed.error) firstError = firstError || parsed.error;
    else if (!parsed.empty) body[spec.wire] = parsed.value;
  }
  if (firstError) { toast(`Not sent: ${firstError}`); return null; }
  if (Object.keys(body).length === 0) { toast("Type a new value in a field first", "warn"); return null; }
  return body;
}

// More than CONFIRM_ALTITUDE_JUMP_M of altitude for any target: the operator confirms first.
function confirmJump(ids, altitudeM) {
  let worst = null;
  for (const id of ids) {
    const drone = state.drones.get(id);
    const from = drone.altitude_m ?? drone.setpoint_altitude_m ?? 0;
    const jump = Math.abs(altitudeM - from);
    if (jump > CONFIRM_ALTITUDE_JUMP_M && (worst === null || jump > worst.jump)) worst = { id, from, jump };
  }
  if (worst === null) return true;
  return window.confirm(`Altitude ${altitudeM} m is a ${worst.jump.toFixed(1)} m change for drone ${worst.id} ` +
    `(now at ${worst.from.toFixed(1)} m). Send it?`);
}

async function applySetpoint(submit) {
  submit.preventDefault();
  const ids = targets();
  if (ids.length === 0) { toast("Select a live drone first", "warn"); return; }
  const body = formSetpoint();
  if (body === null) return;
  if ("altitude_m" in body && !confirmJump(ids, body.altitude_m)) { toast("Setpoint not sent", "warn"); return; }
  const sent = SETPOINT_FIELDS.filter((spec) => edited.has(spec.input))
    .map((spec) => [spec.input, $(spec.input).value]);
  const answer = ids.length === 1
    ? await command(`Drone ${ids[0]} setpoint`, "PUT", `/api/drones/${ids[0]}/setpoint`, body)
    : await command(`Drones ${ids.join(", ")} setpoint`, "PUT", "/api/group/setpoint", { drones: ids, ...body });
  if (!answer) return;
  for (const [input, text] of sent) {  // a field typed in again meanwhile stays edited
    if ($(input).value === text) edited.delete(input);
  }
}

function groupCommand(verb, path) {
  const ids = targets();
  if (ids.length === 0) return;
  if (ids.length === 1) command(`Drone ${ids[0]} ${verb}`, "POST", `/api/drones/${ids[0]}/${path}`);
  else command(`Drones ${ids.join(", ")} ${verb}`, "POST", `/api/group/${path}`, { drones: ids });
}

async function forgetSelected() {
  for (const id of selection.list) {
    const drone = state.drones.get(id);
    if (drone && isGone(drone)) await command(`Forget drone ${id}`, "DELETE", `/api/drones/${id}`);
  }
}

// ---------- header ----------
function renderSummary(now, linkStale) {
  let flying = 0;
  let lost = 0;
  for (const drone of state.drones.values()) {
    if (AIRBORNE.has(drone.mode)) flying += 1;
    if (drone.mode === "lost") lost += 1;
  }
  $("stat-drones").textContent = String(state.drones.size);
  $("stat-flying").textContent = String(flying);
  $("stat-lost").textContent = String(lost);
  const up = state.tS === null || state.startedS === null ? null : state.tS - state.startedS;
  $("stat-uptime").textContent = link.up ? duration(up) : "–";
  const rate = link.rateHz(now);
  $("stat-rate").textContent = rate === null ? "–" : `${rate < 10 ? rate.toFixed(1) : rate.toFixed(0)} /s`;
  $("summary").classList.toggle("stale", linkStale);
  const ageS = (link.ageMs(now) ?? 0) / 1000;
  if (!link.up && link.everUp) {
    const since = duration((now - link.lostAtMs) / 1000);
    setConnection("down", `server lost ${since} ago`);
    banner(`Connection to the server lost ${since} ago — the fleet shown is as it was then; reconnecting…`);
  } else if (!link.up) setConnection("connecting", "connecting…");
  else if (linkStale) setConnection("stale", `no update for ${duration(ageS)}`);
  else setConnection("up", "live");
}

// ---------- wiring ----------
function render() {
  const now = performance.now();
  const linkStale = link.stale(now);
  document.body.classList.toggle("link-stale", linkStale);
  if (state.dirty || linkStale) {
    state.dirty = false;
    table.render(state.drones, state.order, (link.ageMs(now) ?? 0) / 1000, linkStale);
    renderDrone(linkStale);
    if (plots) plots.render(selection.primary);
  }
  renderSummary(now, linkStale);
}

function wire() {
  $("setpoint-form").addEventListener("submit", applySetpoint);
  for (const spec of SETPOINT_FIELDS) {
    $(spec.input).addEventListener("input", () => {
      edited.add(spec.input);
      showError(spec, parseField(spec, $(spec.input).value).error);
    });
  }
  $("drone-takeoff").addEventListener("click", () => groupCommand("take-off", "takeoff"));
  $("drone-land").addEventListener("click", () => groupCommand("land", "land"));
  $("drone-forget").addEventListener("click", forgetSelected);
  $("fleet-takeoff").addEventListener("click", () => command("Fleet take-off", "POST", "/api/fleet/takeoff"));
  $("fleet-land").addEventListener("click", () => command("Fleet land", "POST", "/api/fleet/land"));
}

wire();
plots = new AttitudePlots();
network = new NetworkPanel(() => selection.primary);
network.load();
view.load();
link.connect();
setInterval(render, RENDER_INTERVAL_MS);
