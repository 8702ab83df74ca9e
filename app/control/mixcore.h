/* The mixer of the compiled cascade (app/control/_cascade.c; app/control/mixer.py, Mixer.mix):
 * the allocation's pseudo-inverse applied motor by motor, with the same desaturation — tilt
 * scaled only if it cannot fit at any collective, the collective shifted so tilt and yaw fit, yaw
 * scaled to the most that fits at some collective if it still cannot — and the thrust curve's
 * inverse. */

#ifndef DUMBDRONE_MIXCORE_H
#define DUMBDRONE_MIXCORE_H

#include "cascade.h"

/* The lowest and highest of `count` values, NaN if any is (numpy's min and max). */
static void extremes(const double *values, Py_ssize_t count, double *low, double *high)
{
    *low = *high = values[0];
    for (Py_ssize_t k = 1; k < count; k++) {
        *low = np_minimum(*low, values[k]);
        *high = np_maximum(*high, values[k]);
    }
}

/* Mixer._yaw_room for one drone: the largest yaw scale in [0, 1] at which some collective fits
 * (pairs of motors closing by no more than EPS_N, or already filled by the tilt, do not limit it). */
static double yaw_room(const Fleet *f, const double *tilt, const double *yaw)
{
    Py_ssize_t m = f->motors;
    double room = INFINITY;
    for (Py_ssize_t j = 0; j < m; j++)
        for (Py_ssize_t k = 0; k < m; k++) {
            double spread = tilt[j] - tilt[k], closing = yaw[j] - yaw[k];
            double limit = closing > EPS_N ? np_maximum(f->max_thrust - spread, 0.0) / closing : INFINITY;
            room = np_minimum(room, limit);
        }
    return bound(room, 0.0, 1.0);
}

/* Mixer._fit for one drone: the collective per motor and the yaw scale. */
static double fit(const Fleet *f, double wanted, const double *tilt, const double *yaw, double *yaw_scale)
{
    Py_ssize_t m = f->motors;
    double top = f->max_thrust, both[MAX_MOTORS] = {0.0}, lowest, highest;
    for (Py_ssize_t k = 0; k < m; k++)
        both[k] = tilt[k] + yaw[k];
    extremes(both, m, &lowest, &highest);
    double low = -lowest, high = top - highest;
    *yaw_scale = 1.0;
    if (low <= high)
        return bound(wanted, low, high);
    *yaw_scale = yaw_room(f, tilt, yaw);
    for (Py_ssize_t k = 0; k < m; k++)
        both[k] = tilt[k] + *yaw_scale * yaw[k];
    extremes(both, m, &lowest, &highest);
    low = -lowest, high = top - highest;
    return bound(wanted, low, np_maximum(low, high));
}

/* Mixer.thrust_to_pct of one motor. */
static double thrust_to_pct(const Fleet *f, double thrust)
{
    double ratio = bound(thrust / f->max_thrust, 0.0, 1.0), linear = 1.0 - f->curve_k;
    double command = 2.0 * ratio / (linear + sqrt(linear * linear + 4.0 * f->curve_k * ratio));
    return bound(100.0 * command, 0.0, 100.0);
}

/* Mixer.mix for one drone: its motors' percent and the wrench axes' saturation flags; returns
 * whether any axis saturated. */
static int mix(const Fleet *f, const double wrench[4], double *motors_pct, signed char saturation[4])
{
    Py_ssize_t m = f->motors;
    double top = f->max_thrust, tilt[MAX_MOTORS] = {0.0}, yaw[MAX_MOTORS], lowest, highest;
    for (Py_ssize_t k = 0; k < m; k++)
        tilt[k] = f->mixing[k * 4 + PITCH] * wrench[PITCH] + f->mixing[k * 4 + ROLL] * wrench[ROLL];
    extremes(tilt, m, &lowest, &highest);
    double spread = highest - lowest;
    int limited = 0;
    if (spread > top) {
        double tilt_scale = top / np_maximum(spread, EPS_N);
        for (Py_ssize_t k = 0; k < m; k++)
            tilt[k] *= tilt_scale;
        limited = tilt_scale < 1.0;
    }
    for (Py_ssize_t k = 0; k < m; k++)
        yaw[k] = f->mixing[k * 4 + YAW] * wrench[YAW];
    double wanted = wrench[THRUST] / (double)m, yaw_scale;
    double collective = fit(f, wanted, tilt, yaw, &yaw_scale);
    for (Py_ssize_t k = 0; k < m; k++) {
        double thrust = collective + tilt[k];
        thrust += yaw_scale * yaw[k];
        motors_pct[k] = thrust_to_pct(f, bound(thrust, 0.0, top));
    }
    double shift = collective - wanted;
    saturation[THRUST] = (signed char)((shift < -EPS_N) - (shift > EPS_N));
    saturation[YAW] = yaw_scale < 1.0 - 1e-9 ? sign_flag(wrench[YAW]) : 0;
    saturation[PITCH] = limited ? sign_flag(wrench[PITCH]) : 0;
    saturation[ROLL] = limited ? sign_flag(wrench[ROLL]) : 0;
    return saturation[THRUST] != 0 || saturation[YAW] != 0 || limited;
}

#endif
