/* The sensor-report parser (SPEC.md §2): a canonical report — fields in the canonical order (q, e,
 * b, then the sensors in the table's order) — to numbers, with public API only.
 *
 * report_values(data) gives a report's values for protocol/canonical.py to build its SensorReport
 * from, or None for anything else: the caller then tries the Python paths, which decide, and name
 * the error. parse_reports() writes a batch's rows of numbers (protocol/reportnumbers.py's layout)
 * for the server's report intake. Neither raises on a peer's bytes. The sensor table and the
 * limits come from Python through configure(), so protocol/sensors.py stays the one table.
 *
 * Numbers follow the grammar -?DIGIT+("."DIGIT+)?; the integer fields (q, e, b) take digits only.
 * Sensor values are converted exactly as Python's float() converts them (parse_number, in
 * reportgrammar.h), so the values are bit-identical to the Python paths'. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#include "reportgrammar.h"
#include "reportnumbers.h"

#define MAX_SENSORS REPORT_MAX_SENSORS
#define MAX_ARITY REPORT_MAX_ARITY

typedef struct {
    char letter;
    int arities_mask;            /* bit n set: n values allowed */
    int scalar;                  /* one value held as a float, not a tuple */
    double low[MAX_ARITY], high[MAX_ARITY];
} Sensor;

static Sensor sensors[MAX_SENSORS];
static int sensor_count = 0;
static unsigned long long max_seq = 0, max_held_ms = 0, max_battery = 0;
static Py_ssize_t max_bytes = 0;
/* A row's layout: the four integer fields, then each sensor's values in its largest arity's columns. */
static int column_start[MAX_SENSORS], column_width[MAX_SENSORS];
static Py_ssize_t row_width = 0;

/* After a value: the next is another value of the same field ('/'), or the field ended. */
static int another_value(Cursor *c)
{
    if (c->p < c->end && *c->p == '/') {
        c->p++;
        return 1;
    }
    return 0;
}

/* The values of one sensor field into `values`, their number into *count; 0 if invalid. */
static int sensor_values(Cursor *c, const Sensor *sensor, double values[MAX_ARITY], int *count)
{
    *count = 0;
    do {
        if (*count == MAX_ARITY || !parse_number(c, &values[*count]))
            return 0;
        if (!(sensor->low[*count] <= values[*count] && values[*count] <= sensor->high[*count]))
            return 0;
        (*count)++;
    } while (another_value(c));
    return (sensor->arities_mask & (1 << *count)) != 0;
}

/* A sensor's values as the report holds them: a float, or a tuple of floats; NULL on no memory. */
static PyObject *values_object(const Sensor *sensor, const double values[MAX_ARITY], int count)
{
    if (sensor->scalar)
        return PyFloat_FromDouble(values[0]);
    PyObject *tuple = PyTuple_New(count);
    if (tuple == NULL)
        return NULL;
    for (int i = 0; i < count; i++) {
        PyObject *item = PyFloat_FromDouble(values[i]);
        if (item == NULL) {
            Py_DECREF(tuple);
            return NULL;
        }
        PyTuple_SET_ITEM(tuple, i, item);
    }
    return tuple;
}

/* What parse_report reads of a report (reportnumbers.h). */
typedef ReportNumbers Parsed;

/* After a field's last value: the datagram ends there, or a ':' (passed) leads to the next. */
static int field_ends(Cursor *c)
{
    return c->p == c->end || *c->p++ == ':';
}

/* Whether the next field has the letter `letter` (passed if so). */
static int field_is(Cursor *c, char letter)
{
    if (c->p < c->end && *c->p == letter) {
        c->p++;
        return 1;
    }
    return 0;
}

/* The q, e and b fields that lead a canonical report; 0 if one is malformed. */
static int parse_meta(Cursor *c, Parsed *parsed)
{
    if (field_is(c, 'q') && ((parsed->seq = parse_uint(c, max_seq)) < 0 || !field_ends(c)))
        return 0;
    if (field_is(c, 'e') && ((parsed->echo_seq = parse_uint(c, max_seq)) < 0 || !another_value(c)
                             || (parsed->held_ms = parse_uint(c, max_held_ms)) < 0 || !field_ends(c)))
        return 0;
    if (field_is(c, 'b') && ((parsed->battery = parse_uint(c, max_battery)) < 0 || !field_ends(c)))
        return 0;
    return 1;
}

/* The sensor fields, each at most once and in the table's order, at least one; 0 if invalid. */
static int parse_sensors(Cursor *c, Parsed *parsed)
{
    int next = 0;
    if (c->p == c->end)
        return 0;
    for (;;) {
        while (next < sensor_count && sensors[next].letter != *c->p)
            next++;
        if (next == sensor_count)
            return 0;
        c->p++;
        if (!sensor_values(c, &sensors[next], parsed->values[next], &parsed->counts[next]))
            return 0;
        next++;
        if (c->p == c->end)
            return 1;
        if (*c->p++ != ':' || c->p == c->end)
            return 0;
    }
}

/* A canonical report's numbers into *out, or 0 (anything else, or before configure()). */
static int parse_report(const char *data, Py_ssize_t size, Parsed *out)
{
    if (sensor_count == 0 || size < 2 || size > max_bytes || data[0] != 'S')
        return 0;
    Cursor cursor = {data + 1, data + size};
    memset(out->counts, 0, sizeof(out->counts));
    out->seq = out->echo_seq = out->held_ms = out->battery = -1;
    return parse_meta(&cursor, out) && parse_sensors(&cursor, out);
}

static PyObject *optional_int(long long value)
{
    if (value < 0)
        Py_RETURN_NONE;
    return PyLong_FromLongLong(value);
}

/* report_values(data): None where `data` is not a canonical report (the Python paths decide), else
 * (seq, echo_seq, held_ms, battery_pct, *sensors): None for what is absent, each sensor's values
 * as its SensorReport field holds them (a float for a one-value sensor, else a tuple). */
static PyObject *report_values(PyObject *module, PyObject *data)
{
    Parsed parsed;
    char *buffer;
    Py_ssize_t size;
    if (!PyBytes_Check(data) || PyBytes_AsStringAndSize(data, &buffer, &size) < 0
        || !parse_report(buffer, size, &parsed))
        Py_RETURN_NONE;
    PyObject *out = PyTuple_New(4 + sensor_count);
    if (out == NULL)
        return NULL;
    long long ints[4] = {parsed.seq, parsed.echo_seq, parsed.held_ms, parsed.battery};
    for (int i = 0; i < 4 + sensor_count; i++) {
        PyObject *item;
        if (i < 4)
            item = optional_int(ints[i]);
        else if (parsed.counts[i - 4])
            item = values_object(&sensors[i - 4], parsed.values[i - 4], parsed.counts[i - 4]);
        else
            item = Py_NewRef(Py_None);
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SetItem(out, i, item);
    }
    return out;
}

/* One datagram's row (reportnumbers.py's layout) and its mask: the sensors it carries, or -1. */
static long long write_row(PyObject *data, double *row)
{
    Parsed parsed;
    char *buffer;
    Py_ssize_t size;
    if (!PyBytes_Check(data) || PyBytes_AsStringAndSize(data, &buffer, &size) < 0
        || !parse_report(buffer, size, &parsed))
        return -1;
    row[0] = (double)parsed.seq, row[1] = (double)parsed.echo_seq;
    row[2] = (double)parsed.held_ms, row[3] = (double)parsed.battery;
    long long mask = 0;
    for (int s = 0; s < sensor_count; s++) {
        double *values = row + column_start[s];
        for (int v = 0; v < column_width[s]; v++)
            values[v] = v < parsed.counts[s] ? parsed.values[s][v] : Py_NAN;
        if (parsed.counts[s])
            mask |= 1LL << s;
    }
    return mask;
}

/* parse_reports(datagrams, start, numbers, masks): row i of `numbers` (a writable float64 buffer of
 * len(datagrams) rows of report_width() values) and masks[i] (int64) for every i from `start`. */
static PyObject *parse_reports(PyObject *module, PyObject *args)
{
    PyObject *datagrams;
    Py_ssize_t start;
    Py_buffer numbers, masks;
    if (!PyArg_ParseTuple(args, "O!nw*w*", &PyList_Type, &datagrams, &start, &numbers, &masks))
        return NULL;
    Py_ssize_t count = PyList_Size(datagrams);
    PyObject *result = NULL;
    if (start < 0 || numbers.len < count * row_width * (Py_ssize_t)sizeof(double)
        || masks.len < count * (Py_ssize_t)sizeof(long long))
        PyErr_SetString(PyExc_ValueError, "parse_reports: the buffers are too small for the datagrams");
    else {
        for (Py_ssize_t i = start; i < count; i++)
            ((long long *)masks.buf)[i] = write_row(PyList_GetItem(datagrams, i),
                                                    (double *)numbers.buf + i * row_width);
        result = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&numbers);
    PyBuffer_Release(&masks);
    return result;
}

static PyObject *report_width(PyObject *module, PyObject *unused)
{
    return PyLong_FromSsize_t(row_width);
}

static int read_sensor(PyObject *row, Sensor *sensor)
{
    const char *letter;
    PyObject *arities, *bounds;
    int scalar;
    if (!PyArg_ParseTuple(row, "sO!O!p", &letter, &PyTuple_Type, &arities, &PyTuple_Type, &bounds, &scalar))
        return -1;
    sensor->letter = letter[0];
    sensor->scalar = scalar;
    sensor->arities_mask = 0;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(arities); i++) {
        long arity = PyLong_AsLong(PyTuple_GET_ITEM(arities, i));
        if (arity < 1 || arity > MAX_ARITY) {
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "arity out of range");
            return -1;
        }
        sensor->arities_mask |= 1 << arity;
    }
    for (int i = 0; i < MAX_ARITY; i++)
        sensor->low[i] = 1.0, sensor->high[i] = 0.0;  /* no value there: always refused */
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(bounds) && i < MAX_ARITY; i++)
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(bounds, i), "dd", &sensor->low[i], &sensor->high[i]))
            return -1;
    return 0;
}

/* configure(table, limits): table rows are (letter, arities, bounds, scalar) in canonical order;
 * limits are (max_datagram_bytes, max_seq, max_held_ms, max_battery_pct). */
static PyObject *configure(PyObject *module, PyObject *args)
{
    PyObject *table;
    if (!PyArg_ParseTuple(args, "O!(nKKK)", &PyTuple_Type, &table, &max_bytes, &max_seq, &max_held_ms,
                          &max_battery))
        return NULL;
    if (PyTuple_GET_SIZE(table) > MAX_SENSORS) {
        PyErr_SetString(PyExc_ValueError, "too many sensors");
        return NULL;
    }
    sensor_count = 0;
    int start = 4;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(table); i++) {
        if (read_sensor(PyTuple_GET_ITEM(table, i), &sensors[i]) < 0)
            return NULL;
        int width = 0;
        for (int arity = 1; arity <= MAX_ARITY; arity++)
            if (sensors[i].arities_mask & (1 << arity))
                width = arity;
        column_start[i] = start, column_width[i] = width;
        start += width;
    }
    row_width = start;
    sensor_count = (int)PyTuple_GET_SIZE(table);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"configure", configure, METH_VARARGS, "Give the sensor table and the limits."},
    {"report_values", report_values, METH_O, "A canonical report's values, or None."},
    {"parse_reports", parse_reports, METH_VARARGS, "A batch of datagrams' rows of numbers and masks."},
    {"report_width", report_width, METH_NOARGS, "The numbers in a row of parse_reports."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "protocol._speedups", "The sensor-report parser, to numbers.", -1, methods,
};

PyMODINIT_FUNC PyInit__speedups(void)
{
    return PyModule_Create(&module_def);
}
