// The selected drone's altitude and attitude against their setpoints over the last 30 s (uPlot).
// Reads snapshot rows as `drone.<field>` (a test checks the names against the server's schema).
import { $, DEG, signedDegrees, toast } from "./ui.js";

export const PLOT_WINDOW_S = 30;
const HEIGHT_PX = 170;
const AXIS = { stroke: "#8b98a9", grid: { stroke: "#243042" }, ticks: { stroke: "#243042" } };

function plotOptions(title, series, width) {
  return {
    title, width, height: HEIGHT_PX,
    scales: { x: { time: false, range: () => [-PLOT_WINDOW_S, 0] } },
    legend: { live: false },
    cursor: { drag: { x: false, y: false } },
    axes: [
      { ...AXIS, incrs: [1, 2, 5, 10, 15, 30], values: (u, v) => v.map((s) => `${s.toFixed(0)} s`) },
      { ...AXIS, size: 50 },
    ],
    series: [{}, ...series],
  };
}

function line(label, stroke, dashed) {
  return { label, stroke, width: dashed ? 1.5 : 2, dash: dashed ? [6, 4] : undefined, spanGaps: false,
    points: { show: false } };
}

function newHistory() {
  return { t: [], alt: [], altSp: [], yaw: [], yawSp: [], pitch: [], pitchSp: [], roll: [], rollSp: [] };
}

const toDegrees = (rad) => (rad === null || rad === undefined ? null : rad * DEG);

export class AttitudePlots {
  constructor() {
    this.history = newHistory();
    this.plots = {};
    if (typeof uPlot === "undefined") { toast("plot library missing", "warn"); return; }
    const width = $("plot-altitude").clientWidth || 500;
    this.plots.altitude = new uPlot(plotOptions("Altitude (m)", [
      line("altitude", "#4fc3f7", false), line("setpoint", "#4fc3f7", true)], width),
    [[], [], []], $("plot-altitude"));
    this.plots.attitude = new uPlot(plotOptions("Attitude (°)", [
      line("yaw", "#ffb74d", false), line("yaw setpoint", "#ffb74d", true),
      line("pitch", "#81c784", false), line("pitch setpoint", "#81c784", true),
      line("roll", "#e57373", false), line("roll setpoint", "#e57373", true)], width),
    [[], [], [], [], [], [], []], $("plot-attitude"));
    window.addEventListener("resize", () => this.resize());
  }

  reset() {
    this.history = newHistory();
  }

  record(drone, tS) {
    const h = this.history;
    if (!drone || (h.t.length && tS <= h.t[h.t.length - 1])) return;
    h.t.push(tS);
    h.alt.push(drone.altitude_m);
    h.altSp.push(drone.setpoint_altitude_m);
    h.yaw.push(signedDegrees(drone.yaw_rad));
    h.yawSp.push(signedDegrees(drone.setpoint_yaw_rad));
    h.pitch.push(toDegrees(drone.pitch_rad));
    h.pitchSp.push(toDegrees(drone.setpoint_pitch_rad));
    h.roll.push(toDegrees(drone.roll_rad));
    h.rollSp.push(toDegrees(drone.setpoint_roll_rad));
    while (h.t.length && h.t[0] < tS - PLOT_WINDOW_S) {
      for (const key of Object.keys(h)) h[key].shift();
    }
  }

  resize() {
    for (const [key, plot] of Object.entries(this.plots)) {
      const width = $(`plot-${key}`).clientWidth;
      if (width > 0) plot.setSize({ width, height: HEIGHT_PX });
    }
  }

  render(selected) {
    const h = this.history;
    $("plot-title").textContent = selected === null ? "Altitude and attitude" : `Drone ${selected} · altitude and attitude`;
    if (!this.plots.altitude) return;
    const newest = h.t.length ? h.t[h.t.length - 1] : 0;
    const ago = h.t.map((t) => t - newest);
    this.plots.altitude.setData([ago, h.alt, h.altSp]);
    this.plots.attitude.setData([ago, h.yaw, h.yawSp, h.pitch, h.pitchSp, h.roll, h.rollSp]);
  }
}
