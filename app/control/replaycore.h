/* The predictor's replay and history gathers shared by the compiled entry points of
 * app/control/_replay.c: the nominal model's step (advance), the window's spans, one drone's
 * replay and result (predict_drone), and a slot's newest commands in its ring (newer, gather;
 * gather_windows for a batch).
 * Included once, by _replay.c. */

#ifndef DUMBDRONE_REPLAYCORE_H
#define DUMBDRONE_REPLAYCORE_H

#include <Python.h>
#include "npmath.h"

typedef struct {
    double tau, inverse_inertia[3], mass, drag_per_kg, gravity;
} Model;

/* One drone's replayed state (component order as in the arrays). */
typedef struct {
    double position[3], velocity[3], rotation[3], rates[3], applied[4];
} Flight;

/* NominalReplay._advance for one drone: one step of dt under a constant command. */
static void advance(Flight *f, const double command[4], double dt, const Model *m)
{
    double tau = m->tau, decay = 1.0 - exp(dt * (-1.0 / tau));
    double tau_decay = tau * decay, tau_dt = tau * dt, half_dt = 0.5 * dt, half_dt2 = 0.5 * dt * dt;
    double gap[4], lag_area[4], once[4], body[3], turn[3], middle[3];
    for (int c = 0; c < 4; c++) {
        gap[c] = command[c] - f->applied[c];
        lag_area[c] = gap[c] * tau_decay;
        once[c] = command[c] * dt - lag_area[c];
    }
    for (int c = 0; c < 3; c++) {
        double twice = half_dt2 * command[c + 1] - gap[c + 1] * tau_dt;
        twice += lag_area[c + 1] * tau;
        body[c] = f->rates[c] * dt;
        body[c] += twice * m->inverse_inertia[c];
    }
    for (int c = 0; c < 4; c++)
        f->applied[c] += gap[c] * decay;
    double cp = fmax(cos(f->rotation[1]), 1e-3), sp = sin(f->rotation[1]);
    double cr = cos(f->rotation[2]), sr = sin(f->rotation[2]);
    turn[0] = cr * body[0];
    turn[0] -= sr * body[1];
    turn[0] /= cp;
    turn[1] = sr * body[0];
    turn[1] += cr * body[1];
    turn[2] = body[2] - sp * turn[0];
    for (int c = 0; c < 3; c++) {
        middle[c] = 0.5 * turn[c];
        middle[c] += f->rotation[c];
        f->rotation[c] += turn[c];
        f->rates[c] += once[c + 1] * m->inverse_inertia[c];
    }
    double cy = cos(middle[0]), sy = sin(middle[0]), cpm = cos(middle[1]), spm = sin(middle[1]);
    double crm = cos(middle[2]), srm = sin(middle[2]);
    double accel[3];
    accel[0] = sy * srm - cy * spm * crm;
    accel[1] = cpm * crm;
    accel[2] = sy * spm * crm;
    accel[2] += cy * srm;
    double lift = once[0] / (m->mass * fmax(dt, 1e-9)), drag_divisor = 1.0 + m->drag_per_kg * dt;
    for (int c = 0; c < 3; c++)
        accel[c] *= lift;
    accel[1] -= m->gravity;
    for (int c = 0; c < 3; c++) {
        double previous = f->velocity[c], velocity = accel[c] * dt;
        velocity += previous;
        velocity /= drag_divisor;
        f->position[c] += (previous + velocity) * half_dt;
        f->velocity[c] = velocity;
    }
}

typedef struct {
    const double *position, *velocity, *rotation, *given_rates, *rates, *sent_at, *wrench, *start, *end;
    double max_step, *inside, *out[4];
    Py_ssize_t n, ages;
    long long *pieces; /* (ages, n): the steps each drone's span of each command is replayed in */
} Window;

/* The end of command `age`'s span for drone j (the newest one's is the window's end). */
static double span_end(const Window *w, Py_ssize_t age, Py_ssize_t j)
{
    return age == 0 ? w->end[j] : np_minimum(w->sent_at[(age - 1) * w->n + j], w->end[j]);
}

/* spans()' `inside` for every (age, drone), and the integration steps of each: as many as that
 * drone's span needs, none longer than max_step. */
static void spans(Window *w)
{
    for (Py_ssize_t age = 0; age < w->ages; age++)
        for (Py_ssize_t j = 0; j < w->n; j++) {
            double start = w->start[j], sent = w->sent_at[age * w->n + j];
            double inside = np_nan_to_num(np_maximum(span_end(w, age, j) - np_maximum(sent, start), 0.0), 0.0,
                                          DBL_MAX);
            w->inside[age * w->n + j] = inside;
            w->pieces[age * w->n + j] = inside > 0.0 ? (long long)fmax(1.0, ceil(inside / w->max_step)) : 0;
        }
}

/* Predictor.predict's replay and result for drone j. */
static void predict_drone(const Window *w, Py_ssize_t j, const Model *m)
{
    Py_ssize_t n = w->n;
    Flight f;
    int has_gyro = rows_finite3(w->rates + 3 * j);
    for (int c = 0; c < 3; c++) {
        f.position[c] = np_nan_to_num(w->position[3 * j + c], 0.0, DBL_MAX);
        f.velocity[c] = np_nan_to_num(w->velocity[3 * j + c], 0.0, DBL_MAX);
        f.rotation[c] = np_nan_to_num(w->rotation[3 * j + c], 0.0, DBL_MAX);
        f.rates[c] = has_gyro ? w->rates[3 * j + c] : 0.0;
    }
    for (int c = 0; c < 4; c++)
        f.applied[c] = w->wrench[((w->ages - 1) * 4 + c) * n + j];
    for (Py_ssize_t age = w->ages - 1; age >= 0; age--) {
        double command[4];
        for (int c = 0; c < 4; c++)
            command[c] = w->wrench[(age * 4 + c) * n + j];
        double sent = w->sent_at[age * n + j];
        double before = np_nan_to_num(np_maximum(np_minimum(span_end(w, age, j), w->start[j]) - sent, 0.0), 0.0,
                                      1e3);
        if (before > 0.0) {
            double decay = 1.0 - exp(-before / m->tau);
            for (int c = 0; c < 4; c++)
                f.applied[c] += (command[c] - f.applied[c]) * decay;
        }
        double inside = w->inside[age * n + j];
        long long pieces = w->pieces[age * n + j];
        if (pieces == 0)
            continue; /* a step of no time leaves a finite state as it is */
        double dt = inside / (double)pieces;
        for (long long piece = 0; piece < pieces; piece++)
            advance(&f, command, dt, m);
    }
    f.rotation[0] = np_wrap_angle(f.rotation[0]);
    const double *given[4] = {w->position, w->velocity, w->rotation, w->given_rates};
    double *values[4] = {f.position, f.velocity, f.rotation, f.rates};
    for (int field = 0; field < 4; field++)
        for (int c = 0; c < 3; c++) {
            double value = field == 3 && !has_gyro ? NAN : values[field][c];
            w->out[field][3 * j + c] = isnan(given[field][3 * j + c]) ? NAN : value;
        }
}


/* The newest commands of slot `slot` sent after `start`: with the history in time order (newest first)
 * they lead its ring from `head` on, so the count stops at the first that is not; else all are counted. */
static Py_ssize_t newer(const double *ring_sent, Py_ssize_t history, Py_ssize_t head,
                        Py_ssize_t slot, double start, int in_order)
{
    Py_ssize_t count = 0;
    for (Py_ssize_t age = 0; age < history; age++) {
        int after = ring_sent[slot * history + ((head - age) % history + history) % history] > start;
        if (!after && in_order)
            break;
        count += after;
    }
    return count;
}

/* The ages of one drone's window: the `count` commands it was sent after the window's start
 * (newer()), the one in effect then and `lag_warmup` before it for the motors' lag — the window it
 * would have alone —, at most `ages`, the batch's. Its batch's older ages would only carry the lag
 * state further back: a drone's window does not grow with its batch's longest. */
static Py_ssize_t own_ages(Py_ssize_t count, Py_ssize_t lag_warmup, Py_ssize_t ages)
{
    return count + 1 + lag_warmup < ages ? count + 1 + lag_warmup : ages;
}

/* The newest `own` entries of `slot`'s ring, newest first, into column 0 of out_sent (ages, n)
 * and out_wrench (ages, 4, n) (pointers to the drone's column), and the ages from `own` to `ages`
 * as copies of the oldest of them (they replay nothing: see own_ages()); one never sent reads as
 * hover. */
static void gather(const double *ring_sent, const double *ring_wrench, Py_ssize_t history, Py_ssize_t head,
                   Py_ssize_t slot, const double hover[4], Py_ssize_t own, Py_ssize_t ages, Py_ssize_t n,
                   double *out_sent, double *out_wrench)
{
    for (Py_ssize_t age = 0; age < ages; age++) {
        Py_ssize_t from = age < own ? age : own - 1;
        Py_ssize_t row = ((head - from) % history + history) % history;
        double sent = ring_sent[slot * history + row];
        out_sent[age * n] = sent;
        for (int c = 0; c < 4; c++)
            out_wrench[(age * 4 + c) * n] = isfinite(sent) ? ring_wrench[(slot * history + row) * 4 + c] : hover[c];
    }
}

/* The windows of n drones into out_sent (ages, n) and out_wrench (ages, 4, n): each drone's own
 * (own_ages()) within the batch's `ages` — the most commands any of them was sent after its
 * `start`, plus one, plus `lag_warmup`, at most the history —, which it returns; `counts` (n,) is
 * scratch for each drone's newer(). */
static Py_ssize_t gather_windows(const double *ring_sent, const double *ring_wrench, Py_ssize_t history,
                                 const Py_ssize_t *heads, const Py_ssize_t *slots, const double *start,
                                 const double hover[4], Py_ssize_t n, Py_ssize_t lag_warmup, int in_order,
                                 Py_ssize_t *counts, double *out_sent, double *out_wrench)
{
    Py_ssize_t ages = 0;
    for (Py_ssize_t j = 0; j < n; j++) {
        counts[j] = newer(ring_sent, history, heads[slots[j]], slots[j], start[j], in_order);
        ages = counts[j] > ages ? counts[j] : ages;
    }
    ages = ages + 1 + lag_warmup < history ? ages + 1 + lag_warmup : history;
    for (Py_ssize_t j = 0; j < n; j++)
        gather(ring_sent, ring_wrench, history, heads[slots[j]], slots[j], hover,
               own_ages(counts[j], lag_warmup, ages), ages, n, out_sent + j, out_wrench + j);
    return ages;
}

#endif
