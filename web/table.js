// The fleet table: one row per drone, greyed with "N s ago" once its data is stale, a tick box per
// row for multi-select. Reads snapshot rows as `drone.<field>` (a test checks the names).
import { $, degrees, fixed, heading } from "./ui.js";

// A drone unheard for longer than this is shown as stale (the server declares it lost at 1 s).
export const DRONE_STALE_S = 0.5;
export const isGone = (drone) => drone.mode === "lost" || drone.mode === "disconnected";

const setText = (node, text) => { if (node.textContent !== text) node.textContent = text; };

export class FleetTable {
  constructor(selection) {
    this.selection = selection;  // {has(id), click(id, additive), toggle(id), all(on)}
    this.rows = new Map();
    this.body = document.querySelector("#fleet-table tbody");
    $("pick-all").addEventListener("change", (changed) => selection.all(changed.target.checked));
  }

  makeRow(id) {
    const tr = document.createElement("tr");
    tr.dataset.droneId = String(id);
    tr.innerHTML = `<td class="pick"><input type="checkbox" aria-label="select drone ${id}"></td>
      <td class="num id"></td><td><span class="badge mode"></span></td>
      <td class="num alt"></td><td class="num yaw"></td><td class="num pitch"></td><td class="num roll"></td>
      <td><div class="battery"><div class="battery-fill"></div><span class="battery-text"></span></div></td>
      <td class="num loss"></td><td class="num rtt"></td><td class="num seen"></td>`;
    const box = tr.querySelector("input");
    box.addEventListener("click", (clicked) => { clicked.stopPropagation(); this.selection.toggle(id); });
    tr.addEventListener("click", (clicked) => {
      this.selection.click(id, clicked.ctrlKey || clicked.metaKey || clicked.shiftKey);
    });
    return tr;
  }

  // ageS: seconds since the page's data was fresh (0 while the link is up and fresh).
  fill(tr, drone, ageS, linkStale) {
    const cells = tr.children;
    const picked = this.selection.has(drone.id);
    const box = cells[0].firstChild;
    if (box.checked !== picked) box.checked = picked;
    setText(cells[1], String(drone.id));
    const mode = cells[2].firstChild;
    setText(mode, drone.low_battery && drone.mode !== "landed" ? `${drone.mode} · low batt` : drone.mode);
    mode.className = `badge mode mode-${drone.mode}`;
    setText(cells[3], fixed(drone.altitude_m, 2));
    setText(cells[4], heading(drone.yaw_rad));
    setText(cells[5], degrees(drone.pitch_rad));
    setText(cells[6], degrees(drone.roll_rad));
    const battery = drone.battery_pct;
    const level = battery === null ? 0 : Math.max(0, Math.min(100, battery));
    const fill = cells[7].querySelector(".battery-fill");
    fill.style.width = `${level}%`;
    fill.className = `battery-fill ${level < 20 ? "low" : level < 40 ? "mid" : "ok"}`;
    setText(cells[7].querySelector(".battery-text"), battery === null ? "–" : `${battery.toFixed(0)} %`);
    setText(cells[8], fixed(drone.loss_pct, 1));
    setText(cells[9], fixed(drone.rtt_ms, 1));
    const seenS = drone.last_seen_s === null ? null : drone.last_seen_s + ageS;
    const stale = linkStale || isGone(drone) || (seenS !== null && seenS > DRONE_STALE_S);
    setText(cells[10], seenS === null ? "–" : stale ? `${seenS.toFixed(seenS < 10 ? 1 : 0)} s ago` : "now");
    tr.classList.toggle("stale", stale);
    tr.classList.toggle("selected", picked);
    tr.classList.toggle("primary", drone.id === this.selection.primary);
  }

  render(drones, order, ageS, linkStale) {
    for (const [id, tr] of this.rows) {
      if (!drones.has(id)) { tr.remove(); this.rows.delete(id); }
    }
    let previous = null;
    for (const id of order) {
      let tr = this.rows.get(id);
      if (!tr) { tr = this.makeRow(id); this.rows.set(id, tr); }
      this.fill(tr, drones.get(id), ageS, linkStale);
      const expected = previous ? previous.nextSibling : this.body.firstChild;
      if (expected !== tr) this.body.insertBefore(tr, expected);
      previous = tr;
    }
    $("fleet-empty").hidden = order.length > 0;
    const live = order.filter((id) => !isGone(drones.get(id)));
    $("pick-all").checked = live.length > 0 && live.every((id) => this.selection.has(id));
    $("fleet-table").classList.toggle("link-stale", linkStale);
  }
}
