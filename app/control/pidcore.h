/* One PID loop's update, the rules of app/control/pid.py (PidBank._step), shared by the compiled
 * bank update (_pidstep.c) and the compiled control cascade (_cascade.c).
 *
 * pid_loop_values() gives one (slot, axis) loop's new state fields, in the numpy bank's operations
 * and order — plain arithmetic, so the same doubles: the error (wrapped where the axis has a
 * period, numpy's floored modulo), P, the derivative on the measurement (the given rate where
 * finite, else the wrapped difference over dt; low-passed where the bank has a filter), I with its
 * anti-windup freeze and bounds, the clamped output; a loop whose measurement, setpoint or dt is
 * not usable gets its old state. Bounds clamp as np.maximum and np.minimum do: a NaN stays NaN.
 *
 * Layouts: a bank's arrays are cell-major, (capacity, axes, fields): one loop's PARAMS params lie
 * side by side, and so do its STATES state fields. */

#ifndef DUMBDRONE_PIDCORE_H
#define DUMBDRONE_PIDCORE_H

#include <Python.h>
#include "npmath.h"

enum { KP, KI, KD, TAU, OUT_MIN, OUT_MAX, I_MIN, I_MAX, PARAMS };
enum { INTEGRAL, PREVIOUS, HAS_PREVIOUS, RATE, ERROR, P, I, D, OUTPUT, STATES };

/* Which terms any loop of the bank uses (PidBank._uses): the bank skips the others. */
typedef struct {
    int uses_i, uses_d, filters;
} Uses;

/* The loop's inputs and gains at one (row, axis). */
typedef struct {
    const double *par; /* the loop's PARAMS values */
    double measurement, setpoint, dt, scale, period;
    int has_rate, has_scale, saturation;
    double rate;
} Loop;

static double wrap(double delta, double period)
{
    if (!(period > 0.0))
        return delta;
    delta += 0.5 * period;
    delta = np_mod(delta, period);
    return delta - 0.5 * period;
}

#define PAR(field) (loop->par[(field)])

static double measured_rate(const Loop *loop, const double *old, int filters)
{
    int has_previous = old[HAS_PREVIOUS] > 0;
    double raw;
    if (loop->has_rate && isfinite(loop->rate))
        raw = loop->rate;
    else
        raw = has_previous ? wrap(loop->measurement - old[PREVIOUS], loop->period) / loop->dt : 0.0;
    if (!filters)
        return raw;
    double alpha = loop->dt / (loop->dt + PAR(TAU)), previous_rate = old[RATE];
    return has_previous ? previous_rate + alpha * (raw - previous_rate) : raw;
}

static double integrate(const Loop *loop, const double *out, double integral, double ki, int uses_d)
{
    double error = out[ERROR], unbounded = uses_d ? out[P] + out[D] : out[P];
    unbounded += integral;
    int growing = ki > 0;
    int up = error > 0 && growing, down = error < 0 && growing;
    int up_stop = unbounded >= PAR(OUT_MAX) || loop->saturation > 0;
    int down_stop = unbounded <= PAR(OUT_MIN) || loop->saturation < 0;
    double grown = ki * error;
    grown *= loop->dt;
    grown += integral;
    if ((up && up_stop) || (down && down_stop))
        grown = integral;
    return bound(grown, PAR(I_MIN), PAR(I_MAX));
}

/* PidBank._step for one loop whose inputs are usable: `out` gets the STATES values. */
static void step_loop(const Loop *loop, const double *old, double out[STATES], Uses uses)
{
    out[ERROR] = wrap(loop->setpoint - loop->measurement, loop->period);
    double kp = loop->has_scale ? PAR(KP) * loop->scale : PAR(KP);
    out[P] = kp * out[ERROR];
    if (uses.uses_d) {
        out[RATE] = measured_rate(loop, old, uses.filters);
        out[D] = -(PAR(KD) * out[RATE]);
    } else {
        out[RATE] = loop->has_rate && !isnan(loop->rate) ? loop->rate : 0.0;
        out[D] = 0.0;
    }
    if (uses.uses_i) {
        double ki = loop->has_scale ? PAR(KI) * loop->scale : PAR(KI);
        out[INTEGRAL] = integrate(loop, out, old[INTEGRAL], ki, uses.uses_d);
    } else {
        out[INTEGRAL] = 0.0;
    }
    double output = out[P] + out[INTEGRAL];
    if (uses.uses_d)
        output += out[D];
    out[OUTPUT] = bound(output, PAR(OUT_MIN), PAR(OUT_MAX));
    out[PREVIOUS] = loop->measurement;
    out[HAS_PREVIOUS] = 1.0;
    out[I] = out[INTEGRAL];
}

#undef PAR

/* One loop's new state (PidBank.update): stepped where its inputs are usable, else its old state
 * `old` (STATES fields). */
static void pid_loop_values(const Loop *loop, const double *old, double values[STATES], Uses uses)
{
    int usable = isfinite(loop->measurement + loop->setpoint) && loop->dt > 0 && loop->dt < INFINITY;
    if (usable) {
        step_loop(loop, old, values, uses);
        return;
    }
    for (int field = 0; field < STATES; field++)
        values[field] = old[field];
}

#endif
