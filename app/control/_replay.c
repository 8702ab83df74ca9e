/* The latency predictor's replay of the commands in flight, compiled (app/control/predictor.py).
 *
 * predict() is what Predictor.predict does with numpy once it has the window of commands: the
 * spans each command of the window was in effect (nominalreplay.spans), the replay of the window
 * through the nominal model (NominalReplay.simulate: motor lag, thrust, inertia, drag, gravity)
 * from the reading, and the result with NaN wherever the reading had NaN. It goes drone by drone
 * instead of command by command, with the same operations in the same order on the same doubles —
 * each drone's span of each command in as many steps as that span needs, a drone whose steps are
 * over left as it is — so it gives numpy's results to the last bit or so (only libm's exp, sin and
 * cos may differ from numpy's by an ulp). Every array is C-contiguous float64:
 *
 *   position, velocity, rotation         (n, 3) the reading
 *   given_rates, rates                   (n, 3) the reading's body rates (NaN: no gyro), and
 *                                        those to start from (derived where there is no gyro)
 *   sent_at                              (ages, n) newest command first (-inf: none)
 *   wrench                               (ages, 4, n) thrust, yaw, pitch, roll of each command
 *   start, end                           (n,) when each drone's window starts and ends
 *   out_*                                (n, 3) the predicted state, written
 *   model   (tau, 1/I_yaw, 1/I_pitch, 1/I_roll, mass, drag per kg, gravity), max_step
 *
 * window() gathers that window from the predictor's command history (Predictor._window; each
 * drone's own window, own_ages(), within the batch's),
 * record() logs the commands just sent into it (Predictor.record), and forecast() does a whole
 * Predictor.predict — horizons, window and replay — in one call where every drone has a gyro and
 * no horizon needs the rate blend. extrapolate() is the constant-velocity fallback of load shedding
 * (predictor.predict_state). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "npmath.h"
#include "replaycore.h"
#include "slots.h"
#include <stdlib.h>

#define BUFFERS 13

/* predict(position, velocity, rotation, given_rates, rates, sent_at, wrench, start, end, out_position,
 *         out_velocity, out_rotation, out_rates, n, ages, max_step, tau, inverse_inertia_yaw,
 *         _pitch, _roll, mass, drag_per_kg, gravity): given_rates are the reading's (NaN where it
 *         has none: the result's are NaN there too), rates those to start the replay from. */
static PyObject *predict(PyObject *module, PyObject *args)
{
    Py_buffer b[BUFFERS];
    Window w;
    Model m;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*w*w*w*w*nndddddddd", &b[0], &b[1], &b[2], &b[3], &b[4],
                          &b[5], &b[6], &b[7], &b[8], &b[9], &b[10], &b[11], &b[12], &w.n, &w.ages, &w.max_step, &m.tau,
                          &m.inverse_inertia[0], &m.inverse_inertia[1], &m.inverse_inertia[2], &m.mass,
                          &m.drag_per_kg, &m.gravity))
        return NULL;
    Py_ssize_t n = w.n, ages = w.ages, cell = (Py_ssize_t)sizeof(double);
    Py_ssize_t lengths[BUFFERS] = {3 * n, 3 * n, 3 * n, 3 * n, 3 * n, ages * n, ages * 4 * n, n, n,
                                   3 * n, 3 * n, 3 * n, 3 * n};
    int fits = n >= 0 && ages > 0 && w.max_step > 0;
    for (int i = 0; fits && i < BUFFERS; i++)
        fits = b[i].len == lengths[i] * cell;
    PyObject *result = NULL;
    w.inside = fits ? malloc((size_t)(ages * n + 1) * sizeof(double)) : NULL;
    w.pieces = fits ? malloc((size_t)(ages * n + 1) * sizeof(long long)) : NULL;
    if (!fits) {
        PyErr_SetString(PyExc_ValueError, "predict: an array does not fit the drone and command counts");
    } else if (w.inside == NULL || w.pieces == NULL) {
        PyErr_NoMemory();
    } else {
        w.position = b[0].buf, w.velocity = b[1].buf, w.rotation = b[2].buf, w.given_rates = b[3].buf;
        w.rates = b[4].buf, w.sent_at = b[5].buf, w.wrench = b[6].buf, w.start = b[7].buf, w.end = b[8].buf;
        for (int field = 0; field < 4; field++)
            w.out[field] = b[9 + field].buf;
        spans(&w);
        for (Py_ssize_t j = 0; j < n; j++)
            predict_drone(&w, j, &m);
        result = Py_NewRef(Py_None);
    }
    free(w.inside);
    free(w.pieces);
    for (int i = 0; i < BUFFERS; i++)
        PyBuffer_Release(&b[i]);
    return result;
}

/* window(ring_sent, ring_wrench, heads, slots, start, hover, out_sent, out_wrench, history, capacity, n,
 *        lag_warmup, in_order) -> ages: Predictor._window — the send times (ages, n) and wrenches
 * (ages, 4, n) of each slot's newest `ages` commands, newest first, where `ages` is the most any slot
 * was sent after its `start` plus one plus `lag_warmup` (at most the history); a command never sent
 * (-inf, not finite) reads as `hover`. ring_sent (capacity, history), ring_wrench (capacity,
 * history, 4) — a slot's ring in one block —, heads (capacity,) intp, slots (n,) intp, start
 * (n,), hover (4,); the outputs have room for the whole history and their first `ages` rows are
 * written. */
static PyObject *window(PyObject *module, PyObject *args)
{
    Py_buffer b[8];
    Py_ssize_t history, capacity, n, lag_warmup;
    int in_order;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*w*w*nnnnp", &b[0], &b[1], &b[2], &b[3], &b[4], &b[5], &b[6], &b[7],
                          &history, &capacity, &n, &lag_warmup, &in_order))
        return NULL;
    Py_ssize_t cell = (Py_ssize_t)sizeof(double), index = (Py_ssize_t)sizeof(Py_ssize_t);
    Py_ssize_t lengths[8] = {history * capacity * cell, history * 4 * capacity * cell, capacity * index,
                             n * index, n * cell, 4 * cell, history * n * cell, history * 4 * n * cell};
    int fits = history > 0 && n >= 0 && lag_warmup >= 0;
    for (int i = 0; fits && i < 8; i++)
        fits = b[i].len == lengths[i];
    const Py_ssize_t *heads = b[2].buf, *slots = b[3].buf;
    Py_ssize_t ages = 0, *counts = NULL;
    if (!fits) {
        PyErr_SetString(PyExc_ValueError, "window: an array does not fit the history, slot and drone counts");
    } else if ((fits = slots_in_range(slots, n, capacity, "window"))) {
        counts = malloc((size_t)(n + 1) * sizeof(Py_ssize_t));
        if (counts == NULL) {
            fits = 0;
            PyErr_NoMemory();
        } else {
            ages = gather_windows(b[0].buf, b[1].buf, history, heads, slots, b[4].buf, b[5].buf, n, lag_warmup,
                                  in_order, counts, b[6].buf, b[7].buf);
        }
    }
    free(counts);
    for (int i = 0; i < 8; i++)
        PyBuffer_Release(&b[i]);
    return fits ? PyLong_FromSsize_t(ages) : NULL;
}

/* The scalars of forecast(): the history and batch sizes, the horizon's rules, the replay's model. */
typedef struct {
    Py_ssize_t history, capacity, n, lag_warmup;
    int in_order;
    double now, max_horizon, knee, max_step;
    Model m;
} Forecast;

/* Predictor.predict's horizons: age + rtt clamped to [0, max_horizon], 0 where not finite; into
 * `start` (now − horizon) and `end` (now). 1 when the fast path applies: some horizon above 0 and
 * none beyond the knee of the rate blend (a knee below 0: no blend), every drone with a gyro. */
static int horizons(const Forecast *f, const double *age, const double *rtt, const double *rates, double *start,
                    double *end)
{
    int some = 0;
    for (Py_ssize_t j = 0; j < f->n; j++) {
        double total = age[j] + rtt[j];
        double horizon = isfinite(total) ? bound(total, 0.0, f->max_horizon) : 0.0;
        if ((f->knee >= 0.0 && horizon > f->knee) || !rows_finite3(rates + 3 * j))
            return 0;
        some = some || horizon > 0.0;
        start[j] = f->now - horizon;
        end[j] = f->now;
    }
    return some;
}

/* The window of every drone (window()) and its replay (predict()) into `w`, whose reading and
 * outputs are set; 1 done, 0 where the fast path does not apply, -1 out of memory. */
static int forecast_all(Window *w, const Forecast *f, const double *ring_sent, const double *ring_wrench,
                        const Py_ssize_t *heads, const Py_ssize_t *slots, const double *hover,
                        const double *age, const double *rtt)
{
    Py_ssize_t n = f->n, history = f->history;
    double *times = malloc((size_t)(2 * n + 1) * sizeof(double));
    double *sent = malloc((size_t)(history * n + 1) * sizeof(double));
    double *wrench = malloc((size_t)(history * 4 * n + 1) * sizeof(double));
    w->inside = malloc((size_t)(history * n + 1) * sizeof(double));
    w->pieces = malloc((size_t)(history * n + 1) * sizeof(long long));
    Py_ssize_t *counts = malloc((size_t)(n + 1) * sizeof(Py_ssize_t));
    int done = times && sent && wrench && w->inside && w->pieces && counts ? 1 : -1;
    if (done == 1)
        done = horizons(f, age, rtt, w->rates, times, times + n);
    if (done == 1) {
        Py_ssize_t ages = gather_windows(ring_sent, ring_wrench, history, heads, slots, times, hover, n,
                                         f->lag_warmup, f->in_order, counts, sent, wrench);
        w->n = n, w->ages = ages, w->max_step = f->max_step;
        w->sent_at = sent, w->wrench = wrench, w->start = times, w->end = times + n;
        spans(w);
        for (Py_ssize_t j = 0; j < n; j++)
            predict_drone(w, j, &f->m);
    }
    free(times);
    free(sent);
    free(wrench);
    free(w->inside);
    free(w->pieces);
    free(counts);
    return done;
}

#define FORECAST_BUFFERS 14

/* forecast(ring_sent, ring_wrench, heads, slots, position, velocity, rotation, rates, age, rtt, hover,
 *          out_position, out_velocity, out_rotation, out_rates, history, capacity, n, lag_warmup,
 *          in_order, now, max_horizon, knee, max_step, tau, inverse_inertia_yaw, _pitch, _roll, mass,
 *          drag_per_kg, gravity) -> done: Predictor.predict in one call — the horizons of the
 * reading's `age` and round trip `rtt` (n,), window() from the history (its arrays as there) and
 * predict() from the reading (n, 3 each; the gyro's rates to start from) into the outputs (n, 3).
 * False, with nothing written, where it does not apply (see horizons(); the caller then takes the
 * steps one by one). */
static PyObject *forecast(PyObject *module, PyObject *args)
{
    Py_buffer b[FORECAST_BUFFERS + 1];
    Forecast f;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*y*y*w*w*w*w*nnnnpddddddddddd", &b[0], &b[1], &b[2], &b[3],
                          &b[4], &b[5], &b[6], &b[7], &b[8], &b[9], &b[10], &b[11], &b[12], &b[13], &b[14],
                          &f.history, &f.capacity, &f.n, &f.lag_warmup, &f.in_order, &f.now, &f.max_horizon,
                          &f.knee, &f.max_step, &f.m.tau, &f.m.inverse_inertia[0], &f.m.inverse_inertia[1],
                          &f.m.inverse_inertia[2], &f.m.mass, &f.m.drag_per_kg, &f.m.gravity))
        return NULL;
    Py_ssize_t n = f.n, cell = (Py_ssize_t)sizeof(double), index = (Py_ssize_t)sizeof(Py_ssize_t);
    Py_ssize_t lengths[FORECAST_BUFFERS + 1] = {
        f.history * f.capacity * cell, f.history * 4 * f.capacity * cell, f.capacity * index, n * index,
        3 * n * cell, 3 * n * cell, 3 * n * cell, 3 * n * cell, n * cell, n * cell, 4 * cell,
        3 * n * cell, 3 * n * cell, 3 * n * cell, 3 * n * cell};
    int fits = f.history > 0 && n >= 0 && f.lag_warmup >= 0 && f.max_step > 0;
    for (int i = 0; fits && i <= FORECAST_BUFFERS; i++)
        fits = b[i].len == lengths[i];
    int done = -2;
    if (!fits) {
        PyErr_SetString(PyExc_ValueError, "forecast: an array does not fit the history, slot and drone counts");
    } else if (slots_in_range(b[3].buf, n, f.capacity, "forecast")) {
        Window w;
        w.position = b[4].buf, w.velocity = b[5].buf, w.rotation = b[6].buf;
        w.given_rates = w.rates = b[7].buf;
        for (int field = 0; field < 4; field++)
            w.out[field] = b[11 + field].buf;
        done = n == 0 ? 0
                      : forecast_all(&w, &f, b[0].buf, b[1].buf, b[2].buf, b[3].buf, b[10].buf, b[8].buf, b[9].buf);
        if (done < 0)
            PyErr_NoMemory();
    }
    for (int i = 0; i <= FORECAST_BUFFERS; i++)
        PyBuffer_Release(&b[i]);
    return done >= 0 ? PyBool_FromLong(done) : NULL;
}

/* The most motors an airframe of the record may have (an octocopter has 8). */
#define MAX_MOTORS 32

/* The nominal thrust curve of one motor: percent -> newtons (Mixer.pct_to_thrust, in its order). */
static double thrust_of(double pct, double max_thrust, double curve_k)
{
    double command = bound(pct / 100.0, 0.0, 1.0);
    return max_thrust * (curve_k * command * command + (1.0 - curve_k) * command);
}

/* The predictor's history rings and each slot's newest entry. */
typedef struct {
    double *sent, *wrench;
    Py_ssize_t *heads, history;
} Ring;

/* One command into `slot`'s ring: its head moves one on, there go the send time and the wrench
 * (the allocation (4, motors) times the thrust of each motor's percent). */
static void log_command(const Ring *ring, Py_ssize_t slot, double sent_at, const double *percent,
                        const double *allocation, Py_ssize_t motors, double max_thrust, double curve_k)
{
    Py_ssize_t head = (ring->heads[slot] + 1) % ring->history, at = slot * ring->history + head;
    double thrust[MAX_MOTORS];
    for (Py_ssize_t m = 0; m < motors; m++)
        thrust[m] = thrust_of(percent[m], max_thrust, curve_k);
    ring->heads[slot] = head;
    ring->sent[at] = sent_at;
    for (int row = 0; row < 4; row++) {
        double wrench = 0.0;
        for (Py_ssize_t m = 0; m < motors; m++)
            wrench += allocation[row * motors + m] * thrust[m];
        ring->wrench[at * 4 + row] = wrench;
    }
}

/* record(ring_sent, ring_wrench, heads, slots, motors, allocation, sent_at, max_thrust, curve_k,
 *        history, capacity, n, motor_count) -> recorded: Predictor.record — each slot's head moves
 * one on (heads updated), and there go the send time and the wrench of its command: the
 * allocation matrix (4, motor_count) times the motors' thrust (the curve of `motors` (n,
 * motor_count) percent). False, with nothing written, when a slot is named twice (numpy's
 * assignment would keep one of them; the caller then does it with numpy). */
static PyObject *record(PyObject *module, PyObject *args)
{
    Py_buffer b[6];
    double sent_at, max_thrust, curve_k;
    Py_ssize_t history, capacity, n, motors;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "w*w*w*y*y*y*dddnnnn", &b[0], &b[1], &b[2], &b[3], &b[4], &b[5], &sent_at,
                          &max_thrust, &curve_k, &history, &capacity, &n, &motors))
        return NULL;
    Py_ssize_t cell = (Py_ssize_t)sizeof(double), index = (Py_ssize_t)sizeof(Py_ssize_t);
    Py_ssize_t lengths[6] = {history * capacity * cell, history * 4 * capacity * cell, capacity * index,
                             n * index, n * motors * cell, 4 * motors * cell};
    int fits = history > 0 && n >= 0 && motors > 0 && motors <= MAX_MOTORS;
    for (int i = 0; fits && i < 6; i++)
        fits = b[i].len == lengths[i];
    const Py_ssize_t *slots = b[3].buf;
    int once = fits ? distinct_slots(slots, n, capacity, "record") : -1;
    PyObject *result = NULL;
    if (!fits) {
        PyErr_SetString(PyExc_ValueError, "record: an array does not fit the history, slot and motor counts");
    } else if (once >= 0) {
        Ring ring = {b[0].buf, b[1].buf, b[2].buf, history};
        for (Py_ssize_t j = 0; once && j < n; j++)
            log_command(&ring, slots[j], sent_at, (const double *)b[4].buf + j * motors, b[5].buf, motors,
                        max_thrust, curve_k);
        result = PyBool_FromLong(once);
    }
    for (int i = 0; i < 6; i++)
        PyBuffer_Release(&b[i]);
    return result;
}

/* One row of predictor.predict_state: `delay` seconds (NaN and +inf as 0, never below 0) at the
 * reading's velocity and body rates (none without a gyro: the attitude is kept); frames'
 * body_to_euler_rates and wrap_angle, element by element. */
static void extrapolate_row(const double *position, const double *velocity, const double *rotation,
                            const double *rates, double delay, double *out_position, double *out_rotation)
{
    delay = np_maximum(np_nan_to_num(delay, 0.0, 0.0), 0.0);
    int gyro = rows_finite3(rates);
    double about_y = gyro ? rates[0] : 0.0, about_z = gyro ? rates[1] : 0.0, about_x = gyro ? rates[2] : 0.0;
    double cp = np_maximum(cos(rotation[1]), 1e-3), sp = sin(rotation[1]);
    double cr = cos(rotation[2]), sr = sin(rotation[2]);
    double yaw_dot = (cr * about_y - sr * about_z) / cp;
    double dots[3] = {yaw_dot, sr * about_y + cr * about_z, about_x - sp * yaw_dot};
    for (int axis = 0; axis < 3; axis++) {
        out_position[axis] = position[axis] + velocity[axis] * delay;
        out_rotation[axis] = rotation[axis] + dots[axis] * delay;
    }
    out_rotation[0] = np_wrap_angle(out_rotation[0]);
}

/* extrapolate(position, velocity, rotation, rates, delay, out_position, out_rotation, n):
 * predictor.predict_state, the constant-velocity prediction of load shedding, for n drones —
 * (n, 3) arrays and delay (n,), C-contiguous float64; the velocity and rates are the reading's. */
static PyObject *extrapolate(PyObject *module, PyObject *args)
{
    Py_buffer b[7];
    Py_ssize_t n;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*w*w*n", &b[0], &b[1], &b[2], &b[3], &b[4], &b[5], &b[6], &n))
        return NULL;
    Py_ssize_t cell = (Py_ssize_t)sizeof(double);
    int fits = n >= 0;
    for (int i = 0; fits && i < 7; i++)
        fits = b[i].len == (i == 4 ? n : 3 * n) * cell;
    if (fits) {
        const double *position = b[0].buf, *velocity = b[1].buf, *rotation = b[2].buf, *rates = b[3].buf;
        const double *delay = b[4].buf;
        double *out_position = b[5].buf, *out_rotation = b[6].buf;
        for (Py_ssize_t j = 0; j < n; j++)
            extrapolate_row(position + 3 * j, velocity + 3 * j, rotation + 3 * j, rates + 3 * j, delay[j],
                            out_position + 3 * j, out_rotation + 3 * j);
    } else {
        PyErr_SetString(PyExc_ValueError, "extrapolate: an array does not fit the drone count");
    }
    for (int i = 0; i < 7; i++)
        PyBuffer_Release(&b[i]);
    return fits ? Py_NewRef(Py_None) : NULL;
}

static PyMethodDef methods[] = {
    {"predict", predict, METH_VARARGS, "Predict each drone's state by replaying its commands in flight."},
    {"window", window, METH_VARARGS, "Gather each drone's newest commands from the predictor's history."},
    {"record", record, METH_VARARGS, "Log the commands just sent into the predictor's history."},
    {"forecast", forecast, METH_VARARGS, "The window and replay of every drone in one call."},
    {"extrapolate", extrapolate, METH_VARARGS, "Carry each drone's state forward at constant velocity."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_replay", NULL, 0, methods};

PyMODINIT_FUNC PyInit__replay(void)
{
    return PyModule_Create(&module_def);
}
