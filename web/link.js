// The link to the server: the websocket /api/ws, reconnected with back-off, and what the page can
// say of it — up or lost (and since when), the snapshot rate the page actually receives.
import { api, apiToken, askToken } from "./ui.js";

// No snapshot for this long on an open socket: the data is shown as stale.
export const STALE_AFTER_MS = 1500;
const RATE_WINDOW_MS = 5000;

export class Link {
  constructor(handlers) {
    this.handlers = handlers;  // {hello, snapshot, event, follow, up(lostMs), down()}
    this.socket = null;
    this.retryMs = 500;
    this.opened = false;
    this.upSinceMs = null;      // when the current socket opened (null while down)
    this.lostAtMs = null;       // when the link was lost (null while up or never up)
    this.everUp = false;
    this.lastFrameMs = null;    // arrival of the newest snapshot
    this.frameTimes = [];       // arrivals within the last RATE_WINDOW_MS
  }

  connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const token = apiToken();
    const query = token ? `?token=${encodeURIComponent(token)}` : "";
    const socket = new WebSocket(`${scheme}://${location.host}/api/ws${query}`);
    this.socket = socket;
    this.opened = false;
    socket.addEventListener("open", () => this.onOpen());
    socket.addEventListener("message", (message) => this.onMessage(message));
    socket.addEventListener("close", () => this.onClose(socket));
  }

  onOpen() {
    this.opened = true;
    this.retryMs = 500;
    const now = performance.now();
    const lostMs = this.lostAtMs === null ? null : now - this.lostAtMs;
    this.upSinceMs = now;
    this.lostAtMs = null;
    this.everUp = true;
    this.frameTimes = [];
    this.handlers.up(lostMs);
  }

  onMessage(message) {
    let data;
    try { data = JSON.parse(message.data); } catch (error) { return; }
    if (data.type === "snapshot") {
      const now = performance.now();
      this.lastFrameMs = now;
      this.frameTimes.push(now);
      this.handlers.snapshot(data);
    } else if (data.type === "event") this.handlers.event(data);
    else if (data.type === "hello") this.handlers.hello(data);
    else if (data.type === "follow") this.handlers.follow(data.drone);
  }

  onClose(socket) {
    if (socket !== this.socket) return;
    if (!this.opened) this.refusedToken();
    if (this.upSinceMs !== null) {
      this.upSinceMs = null;
      this.lostAtMs = performance.now();
      this.handlers.down();
    }
    setTimeout(() => this.connect(), this.retryMs);
    this.retryMs = Math.min(this.retryMs * 2, 4000);
  }

  // A socket refused before it opened: ask for a token if the server wants one we lack.
  async refusedToken() {
    try {
      const health = await api("GET", "/api/health");
      if (health && health.api_token_required) askToken();
    } catch (error) { /* the server is down: the retry will tell */ }
  }

  get up() { return this.upSinceMs !== null; }

  // The data on the page is stale: no link, or no snapshot for a while.
  stale(now = performance.now()) {
    if (!this.up) return true;
    const newest = this.lastFrameMs === null ? this.upSinceMs : Math.max(this.lastFrameMs, this.upSinceMs);
    return now - newest > STALE_AFTER_MS;
  }

  // Milliseconds since the data was last fresh (the newest snapshot), or null if never.
  ageMs(now = performance.now()) {
    return this.lastFrameMs === null ? null : now - this.lastFrameMs;
  }

  // Snapshots received per second over the last few seconds of this connection.
  rateHz(now = performance.now()) {
    while (this.frameTimes.length && now - this.frameTimes[0] > RATE_WINDOW_MS) this.frameTimes.shift();
    if (!this.up) return 0;
    const spanMs = Math.min(RATE_WINDOW_MS, now - this.upSinceMs);
    return spanMs < 500 ? null : this.frameTimes.length / (spanMs / 1000);
  }
}
