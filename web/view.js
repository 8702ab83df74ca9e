// The embedded 3D view (viser, its own server and port): shown in an iframe, told which drone to
// follow, reloaded when the console's link comes back (a restarted server is a new viser).
import { $, api, toast } from "./ui.js";

// Below about 576 px viser lays itself out for a phone, its panel over the scene: a narrower
// frame is drawn at this width and scaled down to fit.
const MIN_VIEW_WIDTH_PX = 600;

function fit(holder) {
  const iframe = holder.querySelector("iframe");
  if (!iframe) return;
  const width = holder.clientWidth;
  const height = holder.clientHeight;
  const scale = Math.min(1, width / MIN_VIEW_WIDTH_PX);
  iframe.style.width = `${width / scale}px`;
  iframe.style.height = `${height / scale}px`;
  iframe.style.transform = scale < 1 ? `scale(${scale})` : "";
}

export class View3D {
  constructor() {
    this.url = null;
    this.following = null;
    this.wanted = null;  // the console's drone, kept while the view is still loading
    const holder = $("view-frame");
    new ResizeObserver(() => fit(holder)).observe(holder);
  }

  async load() {
    let view = null;
    try { view = await api("GET", "/api/view"); } catch (error) { view = null; }
    this.url = view ? view.url : null;
    this.following = view ? view.following : null;
    const holder = $("view-frame");
    const link = $("view-link");
    holder.querySelectorAll("iframe").forEach((old) => old.remove());
    if (!this.url) { $("view-off").hidden = false; link.hidden = true; return; }
    $("view-off").hidden = true;
    const iframe = document.createElement("iframe");
    iframe.src = this.url;
    iframe.title = "3D view of the fleet";
    holder.appendChild(iframe);
    fit(holder);
    link.href = this.url;
    link.hidden = false;
    this.state("");
    if (this.wanted !== null) this.follow(this.wanted);  // chosen before the view was known
  }

  // Called when the console's link is up again: a fresh iframe reaches the (new) viser server,
  // told to follow the console's drone.
  async reconnect(primary) {
    await this.load();
    if (primary !== null) this.follow(primary);
  }

  state(text) {
    $("view-state").textContent = text;
    $("view-frame").classList.toggle("stale", Boolean(text));
  }

  follow(droneId) {
    this.wanted = droneId;
    if (!this.url || droneId === this.following) return;
    this.following = droneId;
    api("PUT", "/api/view/follow", { drone_id: droneId }).catch((error) => {
      this.following = null;
      toast(`3D view: ${error.message}`, "warn");
    });
  }
}
