/* A tick's motor commands written at once (protocol/canonical.py, app/engine/group.py).
 *
 * encode_motor_rows gives, per row of motor values, the bytes protocol.encode writes for that
 * MotorCommand (SPEC.md §3), by the same arithmetic as app.engine.group's numpy encoder: a value
 * times 10^4 rounded half-to-even gives its four decimals, and a row whose product lies within
 * tie_margin of a half — where that rounding could differ from the exact decimal one — is left to
 * the caller, as are values outside [0, 100] and sequence numbers the wire cannot carry. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

/* The digits of `value` at `out`; returns the end. */
static char *write_uint(char *out, unsigned long long value)
{
    char digits[24];
    int count = 0;
    do {
        digits[count++] = (char)('0' + value % 10);
        value /= 10;
    } while (value);
    while (count)
        *out++ = digits[--count];
    return out;
}

/* One motor value as the wire writes it (at most four decimals, no trailing zeros), or NULL
 * where the value is out of [0, 100], not finite, or within `tie_margin` of a rounding tie. */
static char *write_motor(char *out, double value, double tie_margin)
{
    if (!(value >= 0.0 && value <= 100.0))
        return NULL;
    double scaled = value * 10000.0;
    if (!(fabs(scaled - floor(scaled) - 0.5) > tie_margin))
        return NULL;
    long long ticks = (long long)nearbyint(scaled);
    out = write_uint(out, (unsigned long long)(ticks / 10000));
    int fraction = (int)(ticks % 10000), width = 4;
    if (fraction) {
        while (fraction % 10 == 0)
            fraction /= 10, width--;
        *out++ = '.';
        for (int place = width - 1; place >= 0; place--, fraction /= 10)
            out[place] = (char)('0' + fraction % 10);
        out += width;
    }
    return out;
}

/* encode_motor_rows(motors, seqs, rows, columns, tie_margin, max_seq): motors a C-contiguous float64
 * buffer of rows x columns percent, seqs an int64 buffer of rows (-1: no sequence number; another
 * negative number or one above the limit: leave the row to the caller). A list of bytes, None
 * for a row the caller must encode itself. */
static PyObject *encode_motor_rows(PyObject *module, PyObject *args)
{
    Py_buffer motors, seqs;
    Py_ssize_t rows, columns;
    double tie_margin;
    unsigned long long max_seq;
    if (!PyArg_ParseTuple(args, "y*y*nndK", &motors, &seqs, &rows, &columns, &tie_margin, &max_seq))
        return NULL;
    PyObject *result = NULL;
    if (rows < 0 || columns < 1 || columns > 16 || motors.len != rows * columns * (Py_ssize_t)sizeof(double)
        || seqs.len != rows * (Py_ssize_t)sizeof(long long)) {
        PyErr_SetString(PyExc_ValueError, "encode_motor_rows: buffer sizes do not match rows and columns");
        goto done;
    }
    result = PyList_New(rows);
    for (Py_ssize_t row = 0; result != NULL && row < rows; row++) {
        const double *values = (const double *)motors.buf + row * columns;
        long long seq = ((const long long *)seqs.buf)[row];
        char line[16 * 10 + 16], *end = line;
        *end++ = 'M';
        for (Py_ssize_t column = 0; end != NULL && column < columns; column++) {
            if (column)
                *end++ = '/';
            end = write_motor(end, values[column], tie_margin);
        }
        if (end != NULL && seq >= 0 && (unsigned long long)seq <= max_seq) {
            *end++ = ':', *end++ = 'q';
            end = write_uint(end, (unsigned long long)seq);
        } else if (seq != -1) {
            end = NULL;
        }
        PyObject *item = end != NULL ? PyBytes_FromStringAndSize(line, end - line) : Py_NewRef(Py_None);
        if (item == NULL)
            Py_CLEAR(result);
        else
            PyList_SET_ITEM(result, row, item);
    }
done:
    PyBuffer_Release(&motors);
    PyBuffer_Release(&seqs);
    return result;
}

static PyMethodDef methods[] = {
    {"encode_motor_rows", encode_motor_rows, METH_VARARGS, "A tick's motor commands, None where left out."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "protocol._motors", "Compiled batch encoder of motor commands.", -1, methods,
};

PyMODINIT_FUNC PyInit__motors(void)
{
    return PyModule_Create(&module_def);
}
