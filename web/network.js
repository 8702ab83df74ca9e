// Network impairment controls: latency, jitter and loss for every link or the selected drone, live.
import { $, api, toast } from "./ui.js";

const SLIDERS = [["net-latency", "latency_ms", "ms"], ["net-jitter", "jitter_ms", "ms"], ["net-loss", "loss_pct", "%"]];
const CLEAR = { latency_ms: 0, jitter_ms: 0, loss_pct: 0 };

export class NetworkPanel {
  constructor(selectedDrone) {
    this.selectedDrone = selectedDrone;  // () => id or null
    this.network = null;
    this.timer = null;
    for (const [id] of SLIDERS) {
      $(id).addEventListener("input", (moved) => this.onSlider(moved));
      $(id).addEventListener("change", (moved) => this.onSlider(moved));
    }
    $("net-scope").addEventListener("change", () => this.show());
    $("net-clear").addEventListener("click", () => this.clear());
  }

  droneScope() {
    return $("net-scope").value === "drone" ? this.selectedDrone() : null;
  }

  show() {
    if (!this.network) return;
    const drone = this.droneScope();
    const overrides = this.network.drones || {};
    const config = drone !== null && overrides[drone] ? overrides[drone] : this.network.global;
    for (const [id, name, unit] of SLIDERS) {
      $(id).value = String(config.to_drone[name]);
      $(`${id}-out`).textContent = `${config.to_drone[name]} ${unit}`;
    }
    let note = "one way, each direction";
    if (drone !== null) note = overrides[drone] ? `drone ${drone} has its own setting` : `drone ${drone} follows all links`;
    $("net-note").textContent = note;
  }

  async load() {
    try {
      this.network = await api("GET", "/api/network");
      this.show();
    } catch (error) {
      toast(`network settings: ${error.message}`, "warn");
    }
  }

  async send(method, body) {
    const wantsDrone = $("net-scope").value === "drone";
    const drone = this.droneScope();
    if (wantsDrone && drone === null) { toast("Select a drone first", "warn"); return; }
    const path = drone === null ? "/api/network" : `/api/network/drones/${drone}`;
    try {
      this.network = await api(method, path, body);
      this.show();
    } catch (error) {
      toast(`Network change rejected: ${error.message}`);
      this.load();
    }
  }

  onSlider(moved) {
    const [id, , unit] = SLIDERS.find(([sliderId]) => sliderId === moved.target.id);
    $(`${id}-out`).textContent = `${$(id).value} ${unit}`;
    const body = {};
    for (const [sliderId, name] of SLIDERS) body[name] = Number($(sliderId).value);
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.send("PUT", body), moved.type === "change" ? 0 : 200);
  }

  clear() {
    if (this.droneScope() !== null) this.send("DELETE");
    else this.send("PUT", CLEAR);
  }
}
