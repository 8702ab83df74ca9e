/* The outbound log's per-command bookkeeping, compiled (app/fleet/outbound.py, OutboundLog).
 *
 * next_seqs(sequenced, command_seq, slots, out, modulus, none) writes into `out` (n,) int64 the
 * number each slot's next command carries: (command_seq[slot] + 1) mod `modulus` (floored, as
 * Python's %), or `none` where the slot's drone is not sequenced — OutboundLog.next_seqs.
 *
 * record(commands_out, motors_pct, command_seq, ring_seq, ring_s, slots, seqs, motors, now_s, none)
 * does what OutboundLog.record does with numpy: for each row, one more command out, the slot's last
 * motors, and where the row has a number, the slot's last number and its send time in the ring at
 * number mod ring size. It returns False, having changed nothing, for slots naming one twice (numpy
 * then runs: its fancy `+=` adds once for a repeated slot).
 *
 * Arrays (C-contiguous): sequenced (cap,) bool, command_seq and commands_out (cap,) int64,
 * motors_pct (cap, m) float64, ring_seq (cap, ring) int64, ring_s (cap, ring) float64, slots (n,)
 * intp, seqs (n,) int64, motors (n, m) float64. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>
#include "../control/slots.h"

static int64_t floored_mod(int64_t value, int64_t modulus)
{
    int64_t rest = value % modulus;
    return rest != 0 && ((rest < 0) != (modulus < 0)) ? rest + modulus : rest;
}

static void release_all(Py_buffer *views, int count)
{
    for (int k = 0; k < count; k++)
        if (views[k].obj != NULL)
            PyBuffer_Release(&views[k]);
}

static PyObject *next_seqs(PyObject *self, PyObject *args)
{
    Py_buffer v[4] = {{0}};
    long long modulus, none;
    if (!PyArg_ParseTuple(args, "y*y*y*w*LL", &v[0], &v[1], &v[2], &v[3], &modulus, &none))
        return NULL;
    Py_ssize_t cap = v[1].len / 8, n = v[2].len / (Py_ssize_t)sizeof(Py_ssize_t);
    PyObject *result = NULL;
    if (modulus == 0 || v[0].len != cap || v[3].len != n * 8) {
        PyErr_SetString(PyExc_ValueError, "next_seqs: the arrays do not fit one another");
    } else if (slots_in_range(v[2].buf, n, cap, "next_seqs")) {
        const unsigned char *sequenced = v[0].buf;
        const int64_t *command_seq = v[1].buf;
        const Py_ssize_t *slots = v[2].buf;
        int64_t *out = v[3].buf;
        for (Py_ssize_t row = 0; row < n; row++)
            out[row] = sequenced[slots[row]] ? floored_mod(command_seq[slots[row]] + 1, modulus) : none;
        result = Py_NewRef(Py_None);
    }
    release_all(v, 4);
    return result;
}

/* The sizes record() checks: capacity, motors, ring and rows. */
typedef struct {
    Py_ssize_t cap, m, ring, n;
} Shape;

static int record_fits(const Py_buffer *v, Shape *s)
{
    s->cap = v[0].len / 8;
    s->n = v[5].len / (Py_ssize_t)sizeof(Py_ssize_t);
    s->m = s->cap > 0 ? v[1].len / 8 / s->cap : 0;
    s->ring = s->cap > 0 ? v[3].len / 8 / s->cap : 0;
    return s->cap > 0 && s->m > 0 && s->ring > 0 && v[1].len == s->cap * s->m * 8 && v[2].len == s->cap * 8
           && v[3].len == s->cap * s->ring * 8 && v[4].len == v[3].len && v[6].len == s->n * 8
           && v[7].len == s->n * s->m * 8;
}

static void record_rows(Py_buffer *v, Shape s, double now_s, int64_t none)
{
    int64_t *commands_out = v[0].buf, *command_seq = v[2].buf, *ring_seq = v[3].buf;
    double *motors_pct = v[1].buf, *ring_s = v[4].buf;
    const Py_ssize_t *slots = v[5].buf;
    const int64_t *seqs = v[6].buf;
    const double *motors = v[7].buf;
    for (Py_ssize_t row = 0; row < s.n; row++) {
        Py_ssize_t slot = slots[row];
        commands_out[slot] += 1;
        memcpy(motors_pct + slot * s.m, motors + row * s.m, (size_t)s.m * sizeof(double));
        if (seqs[row] == none)
            continue;
        Py_ssize_t where = (Py_ssize_t)floored_mod(seqs[row], s.ring);
        command_seq[slot] = seqs[row];
        ring_seq[slot * s.ring + where] = seqs[row];
        ring_s[slot * s.ring + where] = now_s;
    }
}

static PyObject *record(PyObject *self, PyObject *args)
{
    Py_buffer v[8] = {{0}};
    double now_s;
    long long none;
    if (!PyArg_ParseTuple(args, "w*w*w*w*w*y*y*y*dL", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5], &v[6], &v[7],
                          &now_s, &none))
        return NULL;
    Shape shape;
    PyObject *result = NULL;
    if (!record_fits(v, &shape)) {
        PyErr_SetString(PyExc_ValueError, "record: the arrays do not fit one another");
    } else {
        int distinct = distinct_slots(v[5].buf, shape.n, shape.cap, "record");
        if (distinct == 1)
            record_rows(v, shape, now_s, none);
        result = distinct < 0 ? NULL : PyBool_FromLong(distinct);
    }
    release_all(v, 8);
    return result;
}

static PyMethodDef methods[] = {
    {"next_seqs", next_seqs, METH_VARARGS, "The next command numbers of slots (see the module's comment)."},
    {"record", record, METH_VARARGS, "Log commands sent to slots (see the module's comment)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_outbound", "The outbound log's bookkeeping.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__outbound(void)
{
    return PyModule_Create(&module);
}
