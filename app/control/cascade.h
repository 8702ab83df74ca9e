/* The compiled cascade's shared definitions (app/control/_cascade.c): the wrench and world axes,
 * the loops' places in the terms block, the views of the controller's arrays (Bank, Fleet), of
 * the batch (Batch) and of one drone's row (Row), and the per-loop helpers. Included once, by
 * _cascade.c and mixcore.h. */

#ifndef DUMBDRONE_CASCADE_H
#define DUMBDRONE_CASCADE_H

#include <Python.h>
#include "pidcore.h"

#define MAX_MOTORS 32
#define TERMS 5
/* Wrench axes, world axes, and the first of each bank's loops in the terms block. */
enum { THRUST, YAW, PITCH, ROLL };
enum { X, Y, Z };
enum { POSITION_LOOPS = 0, ATTITUDE_LOOPS = 3, VELOCITY_LOOPS = 6, RATE_LOOPS = 9, LOOPS = 12 };
/* A world axis's place among its bank's loops (x, z, then altitude or vy). */
static const int WORLD_LOOP[3] = {0, 2, 1};
static const int TERM_FIELDS[TERMS] = {ERROR, P, I, D, OUTPUT};

static const double MIN_TILT_COS = 0.5, EPS_N = 1e-9;

/* A bank's arrays, cell-major: a loop's PARAMS params and STATES state fields side by side. */
typedef struct {
    const double *params, *periods;
    double *state;
    Uses uses;
} Bank;

typedef struct {
    Bank position, velocity, attitude, rate;
    const double *max_speed, *position_braking, *attitude_braking, *max_tilt, *tan_max_tilt, *knee;
    const double *min_scale, *mixing, *inertia;
    double *last, *held, *derived;
    signed char *mix_saturation, *accel_saturation;
    Py_ssize_t motors;
    double drag_per_kg, tau, mass, gravity, max_collective, max_thrust, curve_k, no_gyro_scale;
} Fleet;

typedef struct {
    const Py_ssize_t *slots;
    const double *position, *velocity, *rotation, *rates, *target, *yaw, *pitch, *roll, *dt, *delay;
    const unsigned char *hold;
    double *motors, *terms;
    unsigned char *saturated;
    Py_ssize_t n;
} Batch;

/* One drone's row: its slot, dt, gain scale and the cosines and sines of its attitude. */
typedef struct {
    Py_ssize_t row, slot;
    double dt, scale, cy, sy, cp, sp, cr, sr;
    const double *rotation;
} Row;

/* np.sign stored as an int8 flag (NaN: 0). */
static signed char sign_flag(double value)
{
    return value > 0 ? 1 : (value < 0 ? -1 : 0);
}

/* One loop of `bank` at `at` (slot · 3 + axis) stepped and stored: its new state in `values`. */
static void bank_step(const Bank *bank, Loop *loop, Py_ssize_t at, double values[STATES])
{
    loop->par = bank->params + at * PARAMS;
    loop->period = bank->periods[at % 3];
    loop->has_scale = 1; /* a scale of 1 leaves kp and ki as they are, as no scale does */
    double *state = bank->state + at * STATES;
    pid_loop_values(loop, state, values, bank->uses);
    for (int field = 0; field < STATES; field++)
        state[field] = values[field];
}

static void reset_loop(const Bank *bank, Py_ssize_t at, double values[STATES])
{
    for (int field = 0; field < STATES; field++)
        bank->state[at * STATES + field] = values[field] = 0.0;
}

static void put_terms(const Batch *b, const Row *r, int loop, const double values[STATES], double output)
{
    double *at = b->terms + loop * TERMS * b->n + r->row;
    for (int term = 0; term < TERMS - 1; term++)
        at[term * b->n] = values[TERM_FIELDS[term]];
    at[(TERMS - 1) * b->n] = output;
}

#endif
