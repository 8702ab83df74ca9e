/* The estimator's inbox turned into rows of numbers at once (app/control/inbox.py), and which
 * sensors a report lacks (app/fleet/drone.py).
 *
 * fill_inbox(inbox, slots, out) writes, for each (report, arrival_s) of the estimator's inbox, a
 * dict of slot → entry, in its order, the slot into the intp buffer `slots` and one row of 14
 * doubles into the C-contiguous float64 buffer `out`: position_m, rotation_rad, gyro_rad_s,
 * accel_m_s2 (three each, NaN where the report lacks the sensor), the arrival time and the
 * sequence number (NaN for none) — what inbox.report_rows_python writes. It returns the rows
 * whose report has no position_m: their position comes from GPS and barometer, in Python.
 *
 * An entry's report may be the datagram itself (a canonical report, as the engine's compiled intake
 * keeps them), read by the parser protocol/_speedups.c lends (reportnumbers.h).
 *
 * absent_mask(report) is a bit per sensor field the report lacks (gyro_rad_s 1, accel_m_s2 2,
 * gps 4, position_m 8, rotation_rad 16, baro_atm 32).
 *
 * A report's fields are read straight from its slots, at the offsets their member descriptors
 * give, for the first class of report seen (by attribute lookup for any other class). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <structmember.h>

#include "../../protocol/reportnumbers.h"

#define WIDTH 14
#define FIELDS 7

enum { POSITION, ROTATION, GYRO, ACCEL, SEQ, GPS, BARO };
static const char *field_names[FIELDS] = {"position_m", "rotation_rad", "gyro_rad_s", "accel_m_s2", "seq",
                                          "gps", "baro_atm"};
static PyObject *names[FIELDS];
static PyTypeObject *slotted_type; /* the class whose slot offsets are known (a borrowed reference kept alive) */
static Py_ssize_t offsets[FIELDS];

/* Learn the slot offsets of `type`'s fields; 0, or -1 (not a slotted class: no error set). */
static int learn_offsets(PyTypeObject *type)
{
    Py_ssize_t found[FIELDS];
    for (int field = 0; field < FIELDS; field++) {
        PyObject *descriptor = PyObject_GetAttr((PyObject *)type, names[field]);
        int slot = descriptor != NULL && PyObject_TypeCheck(descriptor, &PyMemberDescr_Type)
            && ((PyMemberDescrObject *)descriptor)->d_member->type == T_OBJECT_EX;
        if (slot)
            found[field] = ((PyMemberDescrObject *)descriptor)->d_member->offset;
        Py_XDECREF(descriptor);
        if (!slot) {
            PyErr_Clear();
            return -1;
        }
    }
    memcpy(offsets, found, sizeof(found));
    Py_INCREF(type);
    Py_XDECREF(slotted_type);
    slotted_type = type;
    return 0;
}

/* A new reference to field `field` of `report`, or NULL with an exception. */
static PyObject *get_field(PyObject *report, int field)
{
    PyTypeObject *type = Py_TYPE(report);
    if (type == slotted_type || (slotted_type == NULL && learn_offsets(type) == 0)) {
        PyObject *value = *(PyObject **)((char *)report + offsets[field]);
        if (value == NULL) {
            PyErr_Format(PyExc_AttributeError, "%s", field_names[field]);
            return NULL;
        }
        return Py_NewRef(value);
    }
    return PyObject_GetAttr(report, names[field]);
}

/* Three doubles of a vector field at `out`: 0, or 1 and NaN for None; -1 with an exception. */
static int write_vector(PyObject *report, int field, double *out)
{
    PyObject *value = get_field(report, field);
    if (value == NULL)
        return -1;
    int result = 0;
    if (value == Py_None) {
        out[0] = out[1] = out[2] = NAN;
        result = 1;
    } else if (PyTuple_Check(value) && PyTuple_GET_SIZE(value) == 3) {
        for (int i = 0; i < 3 && result == 0; i++) {
            out[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(value, i));
            if (out[i] == -1.0 && PyErr_Occurred())
                result = -1;
        }
    } else {
        PyErr_Format(PyExc_ValueError, "fill_inbox: %s is not three numbers", field_names[field]);
        result = -1;
    }
    Py_DECREF(value);
    return result;
}

/* The parser protocol/_speedups.c lends (reportnumbers.h), and the table's index of the row's four
 * vectors, for a report the engine's intake kept as its datagram; found on first need. */
static const ReportParser *parser;
static int vector_index[4];

/* The report part of a row from a datagram (a canonical report); as write_row. */
static int write_datagram(PyObject *data, double *row)
{
    ReportNumbers numbers;
    if (parser == NULL && (parser = open_report_parser(field_names, 4, vector_index)) == NULL)
        return -1;
    if (!parser->parse(PyBytes_AS_STRING(data), PyBytes_GET_SIZE(data), &numbers)) {
        PyErr_SetString(PyExc_ValueError, "fill_inbox: a datagram is not a canonical sensor report");
        return -1;
    }
    for (int field = 0; field < 4; field++) {
        int index = vector_index[field], present = numbers.counts[index] == 3;
        for (int i = 0; i < 3; i++)
            row[3 * field + i] = present ? numbers.values[index][i] : NAN;
        if (!present && numbers.counts[index]) {
            PyErr_Format(PyExc_ValueError, "fill_inbox: %s is not three numbers", field_names[field]);
            return -1;
        }
    }
    row[13] = numbers.seq < 0 ? NAN : (double)numbers.seq;
    return numbers.counts[vector_index[POSITION]] == 0;
}

/* One entry's row; 1 if its report has no position, 0 if it has one, -1 on an error. The report
 * is a SensorReport or, from the engine's compiled intake, its datagram. */
static int write_row(PyObject *entry, double *row)
{
    if (!PyTuple_Check(entry) || PyTuple_GET_SIZE(entry) != 2) {
        PyErr_SetString(PyExc_TypeError, "fill_inbox: an entry is not a (report, arrival_s) pair");
        return -1;
    }
    PyObject *report = PyTuple_GET_ITEM(entry, 0);
    if (PyBytes_CheckExact(report)) {
        int missing = write_datagram(report, row);
        if (missing < 0)
            return -1;
        row[12] = PyFloat_AsDouble(PyTuple_GET_ITEM(entry, 1));
        return row[12] == -1.0 && PyErr_Occurred() ? -1 : missing;
    }
    int absent[4];
    for (int field = 0; field < 4; field++)
        if ((absent[field] = write_vector(report, field, row + 3 * field)) < 0)
            return -1;
    row[12] = PyFloat_AsDouble(PyTuple_GET_ITEM(entry, 1));
    if (row[12] == -1.0 && PyErr_Occurred())
        return -1;
    PyObject *seq = get_field(report, SEQ);
    if (seq == NULL)
        return -1;
    row[13] = seq == Py_None ? NAN : PyFloat_AsDouble(seq);
    Py_DECREF(seq);
    if (row[13] == -1.0 && PyErr_Occurred())
        return -1;
    return absent[0];
}

/* Row `index` written (by write_row's result `missing`): its index appended to `lacking` where it
 * has no position; 0, or -1 with an exception. */
static int note_row(PyObject *lacking, int missing, Py_ssize_t index)
{
    if (missing != 1)
        return missing < 0 ? -1 : 0;
    PyObject *number = PyLong_FromSsize_t(index);
    int failed = number == NULL || PyList_Append(lacking, number) < 0;
    Py_XDECREF(number);
    return failed ? -1 : 0;
}

/* fill_inbox(inbox, slots, out): see the header; the rows lacking a position. */
static PyObject *fill_inbox(PyObject *module, PyObject *args)
{
    PyObject *inbox, *key, *entry, *lacking = NULL;
    Py_buffer slots, out;
    if (!PyArg_ParseTuple(args, "O!w*w*", &PyDict_Type, &inbox, &slots, &out))
        return NULL;
    Py_ssize_t count = PyDict_GET_SIZE(inbox), position = 0, index = 0;
    Py_ssize_t row_bytes = WIDTH * (Py_ssize_t)sizeof(double), slot_bytes = (Py_ssize_t)sizeof(Py_ssize_t);
    if (out.len != count * row_bytes || slots.len != count * slot_bytes) {
        PyErr_SetString(PyExc_ValueError, "fill_inbox: the buffers do not hold one row and slot per entry");
        goto done;
    }
    lacking = PyList_New(0);
    while (lacking != NULL && PyDict_Next(inbox, &position, &key, &entry)) {
        Py_ssize_t slot = PyLong_AsSsize_t(key);
        double *row = (double *)out.buf + index * WIDTH;
        int missing = slot == -1 && PyErr_Occurred() ? -1 : write_row(entry, row);
        ((Py_ssize_t *)slots.buf)[index] = slot;
        if (note_row(lacking, missing, index++) < 0)
            Py_CLEAR(lacking);
    }
done:
    PyBuffer_Release(&slots);
    PyBuffer_Release(&out);
    return lacking;
}

/* absent_mask(report): see the header. */
static PyObject *absent_mask(PyObject *module, PyObject *report)
{
    static const int fields[6] = {GYRO, ACCEL, GPS, POSITION, ROTATION, BARO};
    long mask = 0;
    for (int bit = 0; bit < 6; bit++) {
        PyObject *value = get_field(report, fields[bit]);
        if (value == NULL)
            return NULL;
        if (value == Py_None)
            mask |= 1L << bit;
        Py_DECREF(value);
    }
    return PyLong_FromLong(mask);
}

static PyMethodDef methods[] = {
    {"fill_inbox", fill_inbox, METH_VARARGS, "The inbox dict's slots and its entries' rows of 14 doubles."},
    {"absent_mask", absent_mask, METH_O, "A bit per sensor field the report lacks."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_inbox", NULL, 0, methods};

PyMODINIT_FUNC PyInit__inbox(void)
{
    for (int i = 0; i < FIELDS; i++)
        if ((names[i] = PyUnicode_InternFromString(field_names[i])) == NULL)
            return NULL;
    return PyModule_Create(&module_def);
}
