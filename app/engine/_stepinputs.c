/* A report-driven step's inputs gathered in one pass, compiled (app/engine/stepinputs.py).
 *
 * gather(only, now_s, controlled, has_state, last_tick_s, estimate, width, delay_s, jitter_s,
 *        target_position_m, target_yaw_rad, target_pitch_rad, target_roll_rad, hold_position,
 *        vectors, scalars, hold, slots, jitter_margin, default_dt_s, min_dt_s, max_dt_s) -> n
 * does, for the slots of `only` (intp) whose `controlled` and `has_state` flags are both set, in
 * their order, what ControlGroup.tick's numpy does before the prediction: the slots kept into
 * `slots`; their dt — now_s less the slot's last tick, `default_dt_s` where that is NaN, within
 * [min_dt_s, max_dt_s] (np.minimum(np.maximum(…))) — and now_s into their last ticks (after every
 * dt is read); their estimate's reading (the first 13 of the `width` columns of `estimate`:
 * position, velocity, rotation, body rates, the time it was read); its age (np.fmax(now_s − read
 * at, 0)); their round trip; the gain schedule's delay, age + round trip + margin · jitter; and
 * their targets. `vectors` is (5, rows, 3): position, velocity, rotation, rates, target position;
 * `scalars` (7, rows): dt, age, round trip, delay, target yaw, pitch, roll; `hold` and `slots`
 * (rows,), rows = len(only); the first n rows of each are written. The same doubles as numpy:
 * plain IEEE arithmetic in its order (built without contracted multiply-adds). A slot named
 * twice is written once, as numpy's fancy assignment does, and every dt is read before any is
 * written. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "../control/npmath.h"
#include "../control/slots.h"

enum { READING = 13, READ_AT = 12 };
enum { V_POSITION, V_VELOCITY, V_ROTATION, V_RATES, V_TARGET, VECTORS };
enum { S_DT, S_AGE, S_RTT, S_DELAY, S_YAW, S_PITCH, S_ROLL, SCALARS };

typedef struct {
    Py_buffer only, controlled, has_state, last_tick, estimate, delay, jitter, target, yaw, pitch, roll, hold;
    Py_buffer vectors, scalars, hold_out, slots_out;
} Buffers;

typedef struct {
    double now, margin, default_dt, min_dt, max_dt;
    Py_ssize_t width, rows, capacity;
} Settings;

static void release(Buffers *b)
{
    Py_buffer *all[] = {&b->only, &b->controlled, &b->has_state, &b->last_tick, &b->estimate, &b->delay,
                        &b->jitter, &b->target, &b->yaw, &b->pitch, &b->roll, &b->hold, &b->vectors,
                        &b->scalars, &b->hold_out, &b->slots_out};
    for (size_t k = 0; k < sizeof(all) / sizeof(all[0]); k++)
        PyBuffer_Release(all[k]);
}

/* Whether every buffer has the size its part needs (a ValueError else). */
static int sizes_fit(const Buffers *b, Settings *s)
{
    Py_ssize_t cap = b->last_tick.len / (Py_ssize_t)sizeof(double), rows = b->only.len / (Py_ssize_t)sizeof(Py_ssize_t);
    Py_ssize_t doubles = cap * (Py_ssize_t)sizeof(double);
    int fit = s->width >= READING && b->controlled.len == cap && b->has_state.len == cap && b->hold.len == cap
              && b->estimate.len == doubles * s->width && b->delay.len == doubles && b->jitter.len == doubles
              && b->yaw.len == doubles && b->pitch.len == doubles && b->roll.len == doubles
              && b->target.len == 3 * doubles && b->vectors.len == VECTORS * rows * 3 * (Py_ssize_t)sizeof(double)
              && b->scalars.len == SCALARS * rows * (Py_ssize_t)sizeof(double) && b->hold_out.len == rows
              && b->slots_out.len == rows * (Py_ssize_t)sizeof(Py_ssize_t);
    if (!fit)
        PyErr_SetString(PyExc_ValueError, "gather: the arrays do not fit the fleet's capacity or the batch");
    s->capacity = cap;
    s->rows = rows;
    return fit;
}

/* The kept slots' rows: all but their last ticks, which are written after. */
static void fill_row(const Buffers *b, const Settings *s, Py_ssize_t row, Py_ssize_t slot)
{
    double *vectors = b->vectors.buf, *scalars = b->scalars.buf;
    const double *estimate = (const double *)b->estimate.buf + slot * s->width;
    const double *target = (const double *)b->target.buf + slot * 3;
    for (int axis = 0; axis < 3; axis++) {
        for (int vector = V_POSITION; vector <= V_RATES; vector++)
            vectors[(vector * s->rows + row) * 3 + axis] = estimate[vector * 3 + axis];
        vectors[(V_TARGET * s->rows + row) * 3 + axis] = target[axis];
    }
    double dt = s->now - ((const double *)b->last_tick.buf)[slot];
    dt = bound(isnan(dt) ? s->default_dt : dt, s->min_dt, s->max_dt);
    double age = fmax(s->now - estimate[READ_AT], 0.0), rtt = ((const double *)b->delay.buf)[slot];
    double margin = s->margin * ((const double *)b->jitter.buf)[slot];
    double *column = scalars + row;
    column[S_DT * s->rows] = dt;
    column[S_AGE * s->rows] = age;
    column[S_RTT * s->rows] = rtt;
    column[S_DELAY * s->rows] = (age + rtt) + margin;
    column[S_YAW * s->rows] = ((const double *)b->yaw.buf)[slot];
    column[S_PITCH * s->rows] = ((const double *)b->pitch.buf)[slot];
    column[S_ROLL * s->rows] = ((const double *)b->roll.buf)[slot];
    ((char *)b->hold_out.buf)[row] = ((const char *)b->hold.buf)[slot] != 0;
}

static Py_ssize_t gather_rows(const Buffers *b, const Settings *s)
{
    const Py_ssize_t *only = b->only.buf;
    const char *controlled = b->controlled.buf, *has_state = b->has_state.buf;
    Py_ssize_t *kept = b->slots_out.buf, n = 0;
    for (Py_ssize_t row = 0; row < s->rows; row++) {
        Py_ssize_t slot = only[row];
        if (controlled[slot] && has_state[slot]) {
            kept[n] = slot;
            fill_row(b, s, n++, slot);
        }
    }
    double *last_tick = b->last_tick.buf;
    for (Py_ssize_t row = 0; row < n; row++)
        last_tick[kept[row]] = s->now;
    return n;
}

/* gather(...) -> n: see the module's comment. */
static PyObject *gather(PyObject *module, PyObject *args)
{
    (void)module;
    Buffers b;
    Settings s;
    if (!PyArg_ParseTuple(args, "y*dy*y*w*y*ny*y*y*y*y*y*y*w*w*w*w*dddd", &b.only, &s.now, &b.controlled,
                          &b.has_state, &b.last_tick, &b.estimate, &s.width, &b.delay, &b.jitter, &b.target,
                          &b.yaw, &b.pitch, &b.roll, &b.hold, &b.vectors, &b.scalars, &b.hold_out, &b.slots_out,
                          &s.margin, &s.default_dt, &s.min_dt, &s.max_dt))
        return NULL;
    PyObject *result = NULL;
    if (sizes_fit(&b, &s) && slots_in_range(b.only.buf, s.rows, s.capacity, "gather"))
        result = PyLong_FromSsize_t(gather_rows(&b, &s));
    release(&b);
    return result;
}

static PyMethodDef methods[] = {
    {"gather", gather, METH_VARARGS, "A report-driven step's slots, dt, reading, delays and targets."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_stepinputs", NULL, 0, methods, NULL, NULL, NULL,
                                        NULL};

PyMODINIT_FUNC PyInit__stepinputs(void)
{
    return PyModule_Create(&module_def);
}
