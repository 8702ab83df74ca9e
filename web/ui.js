// Shared pieces of the console: formatting, messages on the page, REST calls.

export const DEG = 180 / Math.PI;
export const $ = (id) => document.getElementById(id);

// ---------- formatting ----------
// Rounded for show, never "-0.0".
const rounded = (value, digits) => {
  const text = value.toFixed(digits);
  return Number(text) === 0 ? (0).toFixed(digits) : text;
};
export const fixed = (value, digits) => (value === null || value === undefined ? "–" : rounded(value, digits));
export const degrees = (rad, digits = 1) => (rad === null || rad === undefined ? "–" : rounded(rad * DEG, digits));
// A yaw in (-180, 180]: near 0 it reads 0.0 (or -0.1), never 360.0 or 359.9.
export const heading = (rad, digits = 1) => {
  if (rad === null || rad === undefined) return "–";
  const text = rounded(signedDegrees(rad), digits);
  return Number(text) <= -180 ? (180).toFixed(digits) : text;
};
// "42 s", "12 min 05 s", "3 h 04 min".
export function duration(seconds) {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return "–";
  const s = Math.max(0, Math.floor(seconds));
  if (s < 60) return `${s} s`;
  const pad = (n) => String(n).padStart(2, "0");
  if (s < 3600) return `${Math.floor(s / 60)} min ${pad(s % 60)} s`;
  return `${Math.floor(s / 3600)} h ${pad(Math.floor(s / 60) % 60)} min`;
}
export const signedDegrees = (rad) => {
  if (rad === null || rad === undefined) return null;
  const deg = rad * DEG;
  return ((deg + 180) % 360 + 360) % 360 - 180;
};

// ---------- messages ----------
export function toast(text, kind = "error") {
  const item = document.createElement("div");
  item.className = `toast toast-${kind}`;
  item.textContent = text;
  const close = document.createElement("button");
  close.type = "button";
  close.className = "toast-close";
  close.setAttribute("aria-label", "dismiss");
  close.textContent = "×";
  close.addEventListener("click", () => item.remove());
  item.appendChild(close);
  $("toasts").appendChild(item);
  setTimeout(() => item.remove(), kind === "error" ? 9000 : 4000);
}

export function banner(text) {
  const node = $("banner");
  node.hidden = !text;
  node.textContent = text || "";
}

export function setConnection(kind, text) {
  const node = $("connection");
  node.className = `conn conn-${kind}`;
  node.textContent = text;
}

// ---------- API token ----------
// A server that listens beyond loopback wants a bearer token: from the page's URL fragment
// (#token=…, removed from the address bar once read), else asked for when the server refuses.
const TOKEN_KEY = "dumbdrone.apiToken";

export function apiToken() {
  const match = /(?:^#|&)token=([^&]+)/.exec(location.hash);
  if (match) {
    sessionStorage.setItem(TOKEN_KEY, decodeURIComponent(match[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
  return sessionStorage.getItem(TOKEN_KEY) || "";
}

export function askToken() {
  const given = window.prompt("This server needs its API token (printed by dumbdrone serve):");
  if (given && given.trim()) sessionStorage.setItem(TOKEN_KEY, given.trim());
  return apiToken();
}

// ---------- REST ----------
export async function api(method, path, body, retried = false) {
  const options = { method, headers: {} };
  const token = apiToken();
  if (token) options.headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) {
    options.headers["Content-Type"] = "application/json";
    options.body = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(path, options);
  } catch (error) {
    throw new Error(`server unreachable (${error.message})`);
  }
  if (response.status === 401 && !retried && askToken()) return api(method, path, body, true);
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (error) { data = null; }
  if (!response.ok) {
    const detail = data && data.detail ? data.detail : `${response.status} ${response.statusText}`;
    throw new Error(detail);
  }
  return data;
}

// Where failed commands are reported (the alert list): failed(text), partly(text).
let report = { failed: (text) => toast(text), partly: (text) => toast(text, "warn") };
export function reportCommandsTo(sink) { report = sink; }

export async function command(label, method, path, body) {
  try {
    const answer = await api(method, path, body);
    const skipped = answer && answer.skipped ? Object.entries(answer.skipped) : [];
    if (answer && Array.isArray(answer.drones) && answer.drones.length === 0) {
      report.failed(`${label}: no drone could take it${skipped.length ? ` (${skipped[0][1]})` : ""}`);
    } else if (skipped.length) {
      toast(`${label}: done for ${answer.drones.join(", ")}`, "ok");
      report.partly(`${label}: skipped ${skipped.map(([id, why]) => `drone ${id} (${why})`).join("; ")}`);
    } else {
      toast(`${label}: done`, "ok");
    }
    return answer;
  } catch (error) {
    report.failed(`${label} rejected: ${error.message}`);
    toast(`${label} rejected: ${error.message}`);
    return null;
  }
}
