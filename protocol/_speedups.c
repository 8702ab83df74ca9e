/* The decoder's compiled fast path for canonical sensor reports (protocol/fastpath.py, SPEC.md §2).
 *
 * decode_report(data) returns the SensorReport that protocol.decode_general would return for a
 * report whose fields come in the canonical order (q, e, b, then the sensors in the table's
 * order), or None for anything else: the caller then tries the Python paths, which decide, and
 * name the error. It never raises on a peer's bytes. The sensor table, the limits and the classes
 * come from Python through configure(), so protocol/sensors.py stays the one table.
 *
 * Numbers follow the grammar -?DIGIT+("."DIGIT+)?; the integer fields (q, e, b) take digits only.
 * Sensor values are converted exactly as Python's float() converts them (parse_number, in
 * reportgrammar.h), so the values are bit-identical to the Python paths'.
 *
 * The parse itself (parse_report: a report's numbers, no objects) is lent to the other compiled
 * modules through the capsule `report_parser` (reportnumbers.h); decode_report builds its
 * SensorReport from those numbers, and report_numbers(data) shows them to the tests. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>
#include <structmember.h>

#include "reportgrammar.h"
#include "reportnumbers.h"

#define MAX_SENSORS REPORT_MAX_SENSORS
#define MAX_ARITY REPORT_MAX_ARITY
#define MAX_FIELD 32

typedef struct {
    char letter;
    char field[MAX_FIELD];       /* the SensorReport field */
    int arities_mask;            /* bit n set: n values allowed */
    int scalar;                  /* one value stored as a float, not a tuple */
    double low[MAX_ARITY], high[MAX_ARITY];
} Sensor;

static Sensor sensors[MAX_SENSORS];
static int sensor_count = 0;
static unsigned long long max_seq = 0, max_held_ms = 0, max_battery = 0;
static Py_ssize_t max_bytes = 0;
static PyTypeObject *report_type = NULL, *echo_type = NULL;
/* Byte offsets of the slots inside a SensorReport and an Echo (read from their member descriptors). */
static Py_ssize_t sensor_offset[MAX_SENSORS];
static Py_ssize_t seq_offset, echo_offset, battery_offset, command_seq_offset, held_ms_offset;
#define SLOT(object, offset) (*(PyObject **)((char *)(object) + (offset)))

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

/* The parser lent through the capsule (reportnumbers.h): a canonical report's numbers, or 0. */
static int parse_report(const char *data, Py_ssize_t size, ReportNumbers *out)
{
    if (report_type == NULL || size < 2 || size > max_bytes || data[0] != 'S')
        return 0;
    Cursor cursor = {data + 1, data + size};
    memset(out->counts, 0, sizeof(out->counts));
    out->seq = out->echo_seq = out->held_ms = out->battery = -1;
    return parse_meta(&cursor, out) && parse_sensors(&cursor, out);
}

static int sensor_index(const char *field)
{
    for (int i = 0; i < sensor_count; i++)
        if (strcmp(sensors[i].field, field) == 0)
            return i;
    return -1;
}

static const ReportParser report_parser = {parse_report, sensor_index};

static PyObject *make_echo(const Parsed *parsed)
{
    PyObject *command_seq = PyLong_FromLongLong(parsed->echo_seq);
    PyObject *held_ms = PyLong_FromLongLong(parsed->held_ms);
    PyObject *echo = command_seq && held_ms ? echo_type->tp_alloc(echo_type, 0) : NULL;
    if (echo == NULL) {
        Py_XDECREF(command_seq);
        Py_XDECREF(held_ms);
        return NULL;
    }
    SLOT(echo, command_seq_offset) = command_seq;
    SLOT(echo, held_ms_offset) = held_ms;
    return echo;
}

static PyObject *optional_int(long long value)
{
    if (value < 0)
        return Py_NewRef(Py_None);
    return PyLong_FromLongLong(value);
}

/* The frozen SensorReport of a parsed report: allocated and its slots written directly, as the
 * dataclass's own __init__ would leave them (its frozen __setattr__ is for Python code). */
static PyObject *make_report(const Parsed *parsed)
{
    PyObject *seq = optional_int(parsed->seq), *battery = optional_int(parsed->battery);
    PyObject *echo = parsed->echo_seq >= 0 ? make_echo(parsed) : Py_NewRef(Py_None);
    PyObject *values[MAX_SENSORS] = {NULL};
    int made = seq && battery && echo;
    for (int i = 0; made && i < sensor_count; i++) {
        values[i] = parsed->counts[i] ? values_object(&sensors[i], parsed->values[i], parsed->counts[i])
                                      : Py_NewRef(Py_None);
        made = values[i] != NULL;
    }
    PyObject *report = made ? report_type->tp_alloc(report_type, 0) : NULL;
    if (report == NULL) {
        Py_XDECREF(seq);
        Py_XDECREF(battery);
        Py_XDECREF(echo);
        for (int i = 0; i < sensor_count; i++)
            Py_XDECREF(values[i]);
        return NULL;
    }
    for (int i = 0; i < sensor_count; i++)
        SLOT(report, sensor_offset[i]) = values[i];
    SLOT(report, seq_offset) = seq;
    SLOT(report, battery_offset) = battery;
    SLOT(report, echo_offset) = echo;
    return report;
}

static PyObject *decode_report(PyObject *module, PyObject *data)
{
    if (report_type == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "protocol._speedups is not configured");
        return NULL;
    }
    Parsed parsed;
    if (!PyBytes_CheckExact(data) || !parse_report(PyBytes_AS_STRING(data), PyBytes_GET_SIZE(data), &parsed))
        Py_RETURN_NONE;
    return make_report(&parsed);
}

/* report_field(data, index): sensor `index`'s values in a canonical report, as its SensorReport
 * holds them (a float or a tuple), or None where it lacks the sensor; a ValueError for anything
 * that is not a canonical report (the engine keeps only those as datagrams). */
static PyObject *report_field(PyObject *module, PyObject *args)
{
    Py_buffer data;
    int index;
    if (!PyArg_ParseTuple(args, "y*i", &data, &index))
        return NULL;
    Parsed parsed;
    int parsed_ok = parse_report(data.buf, data.len, &parsed);
    PyBuffer_Release(&data);
    if (!parsed_ok || index < 0 || index >= sensor_count) {
        PyErr_SetString(PyExc_ValueError, "report_field: not a canonical sensor report, or no such sensor");
        return NULL;
    }
    if (!parsed.counts[index])
        Py_RETURN_NONE;
    return values_object(&sensors[index], parsed.values[index], parsed.counts[index]);
}

/* report_numbers(data): the parser's numbers, for the tests — None, or (seq, echo_seq, held_ms,
 * battery, sensors) with -1 for an absent integer and per sensor a tuple of its values or None. */
static PyObject *report_numbers(PyObject *module, PyObject *data)
{
    Parsed parsed;
    if (!PyBytes_CheckExact(data) || !parse_report(PyBytes_AS_STRING(data), PyBytes_GET_SIZE(data), &parsed))
        Py_RETURN_NONE;
    PyObject *sensors_out = PyTuple_New(sensor_count);
    for (int i = 0; sensors_out != NULL && i < sensor_count; i++) {
        Sensor as_tuple = sensors[i];
        as_tuple.scalar = 0;
        PyObject *item = parsed.counts[i] ? values_object(&as_tuple, parsed.values[i], parsed.counts[i])
                                          : Py_NewRef(Py_None);
        if (item == NULL)
            Py_CLEAR(sensors_out);
        else
            PyTuple_SET_ITEM(sensors_out, i, item);
    }
    if (sensors_out == NULL)
        return NULL;
    return Py_BuildValue("LLLLN", parsed.seq, parsed.echo_seq, parsed.held_ms, parsed.battery, sensors_out);
}

/* The byte offset of slot `name` of `type` (a __slots__ class), or -1 with an error set. */
static Py_ssize_t slot_offset(PyTypeObject *type, const char *name)
{
    PyObject *descriptor = PyDict_GetItemString(type->tp_dict, name);
    if (descriptor == NULL || !PyObject_TypeCheck(descriptor, &PyMemberDescr_Type)
        || ((PyMemberDescrObject *)descriptor)->d_member->type != T_OBJECT_EX) {
        PyErr_Format(PyExc_TypeError, "%s.%s is not an object slot", type->tp_name, name);
        return -1;
    }
    return ((PyMemberDescrObject *)descriptor)->d_member->offset;
}

static int read_sensor(PyObject *row, Sensor *sensor, Py_ssize_t *offset)
{
    const char *letter, *field;
    PyObject *arities, *bounds;
    int scalar;
    if (!PyArg_ParseTuple(row, "ssO!O!p", &letter, &field, &PyTuple_Type, &arities, &PyTuple_Type,
                          &bounds, &scalar))
        return -1;
    sensor->letter = letter[0];
    if (strlen(field) >= MAX_FIELD) {
        PyErr_SetString(PyExc_ValueError, "a sensor field name is too long");
        return -1;
    }
    strcpy(sensor->field, field);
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
    *offset = slot_offset(report_type, field);
    return *offset < 0 ? -1 : 0;
}

/* configure(table, limits, report_class, echo_class): table rows are (letter, field, arities,
 * bounds, scalar) in canonical order; limits are (max_datagram_bytes, max_seq, max_held_ms,
 * max_battery_pct). */
static PyObject *configure(PyObject *module, PyObject *args)
{
    PyObject *table;
    PyTypeObject *report, *echo;
    if (!PyArg_ParseTuple(args, "O!(nKKK)O!O!", &PyTuple_Type, &table, &max_bytes, &max_seq, &max_held_ms,
                          &max_battery, &PyType_Type, &report, &PyType_Type, &echo))
        return NULL;
    if (PyTuple_GET_SIZE(table) > MAX_SENSORS) {
        PyErr_SetString(PyExc_ValueError, "too many sensors");
        return NULL;
    }
    Py_INCREF(report);
    Py_INCREF(echo);
    Py_XSETREF(report_type, report);
    Py_XSETREF(echo_type, echo);
    sensor_count = 0;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(table); i++)
        if (read_sensor(PyTuple_GET_ITEM(table, i), &sensors[i], &sensor_offset[i]) < 0)
            return NULL;
    if ((seq_offset = slot_offset(report, "seq")) < 0 || (echo_offset = slot_offset(report, "echo")) < 0
        || (battery_offset = slot_offset(report, "battery_pct")) < 0
        || (command_seq_offset = slot_offset(echo, "command_seq")) < 0
        || (held_ms_offset = slot_offset(echo, "held_ms")) < 0)
        return NULL;
    sensor_count = (int)PyTuple_GET_SIZE(table);
    Py_RETURN_NONE;
}


static PyMethodDef methods[] = {
    {"decode_report", decode_report, METH_O,
     "The SensorReport of a canonical report, or None to leave it to the Python paths."},
    {"configure", configure, METH_VARARGS, "Give the sensor table, the limits and the classes."},
    {"report_numbers", report_numbers, METH_O, "A canonical report's numbers, as the lent parser reads."},
    {"report_field", report_field, METH_VARARGS, "One sensor's values in a canonical report, or None."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "protocol._speedups", "Compiled fast path of the sensor-report decoder.",
    -1, methods,
};

PyMODINIT_FUNC PyInit__speedups(void)
{
    PyObject *module = PyModule_Create(&module_def);
    PyObject *capsule = NULL;
    if (module != NULL)
        capsule = PyCapsule_New((void *)&report_parser, REPORT_PARSER_CAPSULE, NULL);
    if (capsule == NULL || PyModule_AddObject(module, "report_parser", capsule) < 0) {
        Py_XDECREF(capsule);
        Py_XDECREF(module);
        return NULL;
    }
    return module;
}
