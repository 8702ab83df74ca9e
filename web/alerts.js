// The alert list: what the operator must see (server lost and back, a drone lost, landed by its
// watchdog or a low battery, a refused registration, a failed command). An alert stays until it is
// acknowledged; the same alert raised again while unacknowledged updates its text and count.
import { $ } from "./ui.js";

const clock = () => new Date().toLocaleTimeString([], { hour12: false });

export class Alerts {
  constructor() {
    this.items = new Map();  // key -> {key, level, text, time, count, node}
    this.serial = 0;
    $("alerts-ack-all").addEventListener("click", () => this.ackAll());
  }

  get count() { return this.items.size; }

  // level: "bad" (needs action), "warn", or "info". key: one alert per key until acknowledged.
  raise(level, text, key = `alert-${(this.serial += 1)}`) {
    let item = this.items.get(key);
    if (item) {
      item.count += 1;
    } else {
      item = { key, count: 1, node: this.makeNode(key) };
      this.items.set(key, item);
      $("alerts").prepend(item.node);
    }
    Object.assign(item, { level, text, time: clock() });
    this.fill(item);
    this.refresh();
    return key;
  }

  makeNode(key) {
    const node = document.createElement("li");
    node.dataset.key = key;
    node.innerHTML = `<span class="alert-time"></span><span class="alert-text"></span>
      <button type="button" class="btn btn-small alert-ack">Ack</button>`;
    node.querySelector(".alert-ack").addEventListener("click", () => this.ack(key));
    return node;
  }

  fill(item) {
    item.node.className = `alert alert-${item.level}`;
    item.node.querySelector(".alert-time").textContent = item.time;
    item.node.querySelector(".alert-text").textContent = item.count > 1 ? `${item.text} (×${item.count})` : item.text;
  }

  ack(key) {
    const item = this.items.get(key);
    if (!item) return;
    item.node.remove();
    this.items.delete(key);
    this.refresh();
  }

  ackAll() {
    for (const key of [...this.items.keys()]) this.ack(key);
  }

  refresh() {
    const count = this.items.size;
    $("alerts-empty").hidden = count > 0;
    $("alerts-ack-all").hidden = count < 2;
    const badge = $("alert-count");
    badge.hidden = count === 0;
    badge.textContent = count === 1 ? "1 alert" : `${count} alerts`;
    const worst = [...this.items.values()].some((item) => item.level === "bad") ? "bad" : "warn";
    badge.className = `alert-count alert-count-${worst}`;
  }
}
