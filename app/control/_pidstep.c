/* One update of a bank of PID loops, compiled (app/control/pid.py, PidBank.update).
 *
 * step() does for each (slot, axis) what PidBank._step and PidBank.update do with numpy, in the
 * same operations and order — plain arithmetic, so the results are the same doubles: the error
 * (wrapped where the axis has a period, numpy's floored modulo), P, the derivative on the
 * measurement (the given rate where finite, else the wrapped difference over dt; low-passed where
 * the bank has a filter), I with its anti-windup freeze and bounds, the clamped output; a row whose
 * measurement, setpoint or dt is not usable keeps its old state. Bounds clamp as np.maximum and
 * np.minimum do: a NaN stays NaN.
 *
 * Arrays (C-contiguous float64 unless said): params (8, capacity, axes), state (9, capacity, axes)
 * updated in place for the given slots, slots (n,) intp, new (9, n, axes) written, measurement and
 * setpoint (n, axes), dt (n,), rate (n, axes) or None, saturation (n, axes) int8 or None,
 * gain_scale (n,) or None, periods (axes,) (0: no wrap). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "npmath.h"

enum { KP, KI, KD, TAU, OUT_MIN, OUT_MAX, I_MIN, I_MAX, PARAMS };
enum { INTEGRAL, PREVIOUS, HAS_PREVIOUS, RATE, ERROR, P, I, D, OUTPUT, STATES };

typedef struct {
    int uses_i, uses_d, filters;
} Uses;

/* The loop's inputs and gains at one (row, axis). */
typedef struct {
    const double *par; /* PARAMS values, `stride` apart */
    Py_ssize_t stride;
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

/* np.minimum(np.maximum(value, low), high). */
static double bound(double value, double low, double high)
{
    return np_minimum(np_maximum(value, low), high);
}

#define PAR(field) (loop->par[(field) * loop->stride])

static double measured_rate(const Loop *loop, const double *old, Py_ssize_t stride, int filters)
{
    int has_previous = old[HAS_PREVIOUS * stride] > 0;
    double raw;
    if (loop->has_rate && isfinite(loop->rate))
        raw = loop->rate;
    else
        raw = has_previous ? wrap(loop->measurement - old[PREVIOUS * stride], loop->period) / loop->dt : 0.0;
    if (!filters)
        return raw;
    double alpha = loop->dt / (loop->dt + PAR(TAU)), previous_rate = old[RATE * stride];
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

/* PidBank._step for one loop: `out` gets the STATES values (`out_stride` apart, as `old`'s). */
static void step_loop(const Loop *loop, const double *old, Py_ssize_t old_stride, double *out_values,
                      Uses uses)
{
    double out[STATES];
    out[ERROR] = wrap(loop->setpoint - loop->measurement, loop->period);
    double kp = loop->has_scale ? PAR(KP) * loop->scale : PAR(KP);
    out[P] = kp * out[ERROR];
    if (uses.uses_d) {
        out[RATE] = measured_rate(loop, old, old_stride, uses.filters);
        out[D] = -(PAR(KD) * out[RATE]);
    } else {
        out[RATE] = loop->has_rate && !isnan(loop->rate) ? loop->rate : 0.0;
        out[D] = 0.0;
    }
    if (uses.uses_i) {
        double ki = loop->has_scale ? PAR(KI) * loop->scale : PAR(KI);
        out[INTEGRAL] = integrate(loop, out, old[INTEGRAL * old_stride], ki, uses.uses_d);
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
    for (int field = 0; field < STATES; field++)
        out_values[field] = out[field];
}

/* An optional argument's buffer (None: not given); 0 on success, -1 with an exception set. */
static int optional_buffer(PyObject *object, Py_buffer *view, Py_ssize_t bytes, const char *name)
{
    view->obj = NULL;
    if (object == Py_None)
        return 0;
    if (PyObject_GetBuffer(object, view, PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    if (view->len != bytes) {
        PyBuffer_Release(view);
        view->obj = NULL;
        PyErr_Format(PyExc_ValueError, "step: %s does not fit the rows and axes", name);
        return -1;
    }
    return 0;
}

typedef struct {
    Py_buffer params, state, slots, new, measurement, setpoint, dt, periods, rate, saturation, scale;
} Buffers;

static void release_all(Buffers *b)
{
    Py_buffer *all[] = {&b->params, &b->state, &b->slots, &b->new, &b->measurement, &b->setpoint,
                        &b->dt, &b->periods, &b->rate, &b->saturation, &b->scale};
    for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++)
        if (all[i]->obj != NULL)
            PyBuffer_Release(all[i]);
}

static int required_fit(Buffers *b, Py_ssize_t capacity, Py_ssize_t n, Py_ssize_t axes)
{
    Py_ssize_t cell = (Py_ssize_t)sizeof(double), table = n * axes * cell;
    if (b->params.len != PARAMS * capacity * axes * cell || b->state.len != STATES * capacity * axes * cell
        || b->slots.len != n * (Py_ssize_t)sizeof(Py_ssize_t) || b->new.len != STATES * table
        || b->measurement.len != table || b->setpoint.len != table || b->dt.len != n * cell
        || b->periods.len != axes * cell)
        return 0;
    const Py_ssize_t *slots = b->slots.buf;
    for (Py_ssize_t row = 0; row < n; row++)
        if (slots[row] < 0 || slots[row] >= capacity)
            return 0;
    return 1;
}

static void step_all(Buffers *b, Py_ssize_t capacity, Py_ssize_t n, Py_ssize_t axes, Uses uses)
{
    const double *params = b->params.buf, *measurement = b->measurement.buf, *setpoint = b->setpoint.buf;
    const double *dt = b->dt.buf, *periods = b->periods.buf, *rate = b->rate.buf, *scale = b->scale.buf;
    const signed char *saturation = b->saturation.buf;
    const Py_ssize_t *slots = b->slots.buf;
    double *state = b->state.buf, *new = b->new.buf;
    Py_ssize_t stride = capacity * axes, out_stride = n * axes;
    for (Py_ssize_t row = 0; row < n; row++) {
        for (Py_ssize_t axis = 0; axis < axes; axis++) {
            Py_ssize_t cell = row * axes + axis, at = slots[row] * axes + axis;
            Loop loop = {params + at, stride, measurement[cell], setpoint[cell], dt[row],
                         scale != NULL ? scale[row] : 1.0, periods[axis], rate != NULL, scale != NULL,
                         saturation != NULL ? saturation[cell] : 0, rate != NULL ? rate[cell] : 0.0};
            double values[STATES];
            int usable = isfinite(loop.measurement + loop.setpoint) && loop.dt > 0 && loop.dt < INFINITY;
            if (usable)
                step_loop(&loop, state + at, stride, values, uses);
            else
                for (int field = 0; field < STATES; field++)
                    values[field] = state[at + field * stride];
            for (int field = 0; field < STATES; field++)
                new[cell + field * out_stride] = values[field];
        }
    }
    for (Py_ssize_t row = 0; row < n; row++)
        for (Py_ssize_t axis = 0; axis < axes; axis++)
            for (int field = 0; field < STATES; field++)
                state[slots[row] * axes + axis + field * stride] = new[row * axes + axis + field * out_stride];
}

/* step(params, state, slots, new, measurement, setpoint, dt, rate, saturation, gain_scale, periods,
 *      capacity, n, axes, uses_i, uses_d, filters) */
static PyObject *step(PyObject *module, PyObject *args)
{
    Buffers b;
    PyObject *rate, *saturation, *scale;
    Py_ssize_t capacity, n, axes;
    Uses uses;
    memset(&b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*w*y*w*y*y*y*OOOy*nnnppp", &b.params, &b.state, &b.slots, &b.new,
                          &b.measurement, &b.setpoint, &b.dt, &rate, &saturation, &scale, &b.periods,
                          &capacity, &n, &axes, &uses.uses_i, &uses.uses_d, &uses.filters))
        return NULL;
    Py_ssize_t table = n * axes;
    if (capacity < 0 || n < 0 || axes < 0 || !required_fit(&b, capacity, n, axes)) {
        release_all(&b);
        PyErr_SetString(PyExc_ValueError, "step: an array does not fit the capacity, rows and axes");
        return NULL;
    }
    if (optional_buffer(rate, &b.rate, table * (Py_ssize_t)sizeof(double), "rate") < 0
        || optional_buffer(saturation, &b.saturation, table, "saturation") < 0
        || optional_buffer(scale, &b.scale, n * (Py_ssize_t)sizeof(double), "gain_scale") < 0) {
        release_all(&b);
        return NULL;
    }
    step_all(&b, capacity, n, axes, uses);
    release_all(&b);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"step", step, METH_VARARGS, "One update of a bank of PID loops for the given slots, in place."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_pidstep", NULL, 0, methods};

PyMODINIT_FUNC PyInit__pidstep(void)
{
    return PyModule_Create(&module_def);
}
