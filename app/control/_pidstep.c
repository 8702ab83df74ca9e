/* One update of a bank of PID loops, compiled (app/control/pid.py, PidBank.update).
 *
 * step() does for each (slot, axis) what PidBank._step and PidBank.update do with numpy, in the
 * same operations and order (the loop's rules are in pidcore.h, shared with _cascade.c) — plain
 * arithmetic, so the results are the same doubles; a row whose measurement, setpoint or dt is not
 * usable keeps its old state. Every new state is computed from the old before any is stored, as
 * numpy does (a slot given twice gets its last row's).
 *
 * Arrays (C-contiguous float64 unless said): params (capacity, axes, 8) and state (capacity, axes,
 * 9), each loop's fields side by side, the state updated in place for the given slots; slots (n,)
 * intp, new (9, n, axes) written, measurement and setpoint (n, axes), dt (n,), rate (n, axes) or
 * None, saturation (n, axes) int8 or None, gain_scale (n,) or None, periods (axes,) (0: no wrap). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "pidcore.h"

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

static void step_all(Buffers *b, Py_ssize_t n, Py_ssize_t axes, Uses uses)
{
    const double *params = b->params.buf, *measurement = b->measurement.buf, *setpoint = b->setpoint.buf;
    const double *dt = b->dt.buf, *periods = b->periods.buf, *rate = b->rate.buf, *scale = b->scale.buf;
    const signed char *saturation = b->saturation.buf;
    const Py_ssize_t *slots = b->slots.buf;
    double *state = b->state.buf, *new = b->new.buf;
    Py_ssize_t out_stride = n * axes;
    for (Py_ssize_t row = 0; row < n; row++) {
        for (Py_ssize_t axis = 0; axis < axes; axis++) {
            Py_ssize_t cell = row * axes + axis, at = slots[row] * axes + axis;
            Loop loop = {params + at * PARAMS, measurement[cell], setpoint[cell], dt[row],
                         scale != NULL ? scale[row] : 1.0, periods[axis], rate != NULL, scale != NULL,
                         saturation != NULL ? saturation[cell] : 0, rate != NULL ? rate[cell] : 0.0};
            double values[STATES];
            pid_loop_values(&loop, state + at * STATES, values, uses);
            for (int field = 0; field < STATES; field++)
                new[cell + field * out_stride] = values[field];
        }
    }
    for (Py_ssize_t row = 0; row < n; row++)
        for (Py_ssize_t axis = 0; axis < axes; axis++)
            for (int field = 0; field < STATES; field++)
                state[(slots[row] * axes + axis) * STATES + field] = new[row * axes + axis + field * out_stride];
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
    step_all(&b, n, axes, uses);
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
