// Strict number entry for the setpoint form: plain decimals only, in the unit the field shows,
// range-checked (in that unit) before anything is sent.
import { DEG } from "./ui.js";

// "3.5", "-2", ".5", "+10.25": nothing else (no "3,5", no "1e2", no "0x10", no letters).
const PLAIN_DECIMAL = /^[+-]?(\d+(\.\d*)?|\.\d+)$/;
// The altitude change that asks for a confirmation first, m.
export const CONFIRM_ALTITUDE_JUMP_M = 10;

// The server's setpoint limits (app/engine/commands.py SETPOINT_LIMITS; a test keeps them in step),
// shown in the field's unit: [input id, label, unit, wire name, snapshot field, low, high, per wire unit].
const FIELDS = [
  ["sp-altitude", "Altitude", "m", "altitude_m", "setpoint_altitude_m", -100, 1000, 1],
  ["sp-yaw", "Yaw", "°", "yaw_rad", "setpoint_yaw_rad", -720, 720, DEG],
  ["sp-pitch", "Pitch", "°", "pitch_rad", "setpoint_pitch_rad", -45.8, 45.8, DEG],
  ["sp-roll", "Roll", "°", "roll_rad", "setpoint_roll_rad", -45.8, 45.8, DEG],
  ["sp-x", "X east", "m", "x_m", "setpoint_x_m", -100000, 100000, 1],
  ["sp-z", "Z south", "m", "z_m", "setpoint_z_m", -100000, 100000, 1],
];

export const SETPOINT_FIELDS = FIELDS.map(([input, label, unit, wire, field, low, high, perWire]) => (
  { input, label, unit, wire, field, low, high, perWire }));

// The shown value of a wire value (radians to degrees where the field shows degrees; a yaw in
// (-180, 180], so that a heading just under 2π reads as 0, not 360).
export const shown = (spec, wireValue) => {
  const value = wireValue * spec.perWire;
  return spec.wire === "yaw_rad" ? 180 - ((180 - value) % 360 + 360) % 360 : value;
};

// Parse what the operator typed: {empty}, {error: message in the field's unit}, or {value} in
// wire units (radians for the degree fields).
export function parseField(spec, text) {
  const raw = text.trim();
  if (raw === "") return { empty: true };
  if (raw.includes(",")) return { error: `${spec.label}: use a point for decimals (3.5, not 3,5)` };
  if (!PLAIN_DECIMAL.test(raw)) return { error: `${spec.label}: "${raw}" is not a plain decimal number` };
  const value = Number(raw);
  if (!(value >= spec.low && value <= spec.high)) {
    return { error: `${spec.label}: must be between ${spec.low} and ${spec.high} ${spec.unit} (got ${raw})` };
  }
  return { value: value / spec.perWire };
}
