/* The 3D view's pass over the drone records, compiled (app/view/fleet.py, _flat_readings).
 *
 * rows(drones, modes, gone) reads, for each record of `drones` (any iterable of DroneRecord)
 * whose mode is not `gone` and whose last position reading has three values, what _flat_readings
 * reads — id, the index of its mode in `modes` (a tuple of the modes in colour order, matched by
 * identity), battery % (NaN for none), position (3), rotation (3; level where it has none) — and
 * returns them as the bytes of a (rows, 9) float64 array. A reading is the newest report's field,
 * else the one kept in `_older` (DroneRecord.reading); a newest report kept as its datagram is read
 * by the parser protocol/_speedups.c lends (reportnumbers.h), once for both fields. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "../slotattr.h"
#include "../../protocol/reportnumbers.h"

enum { COLUMNS = 9 };

/* The attributes read, each reached by slot where it can be (../slotattr.h). */
static SlotName s_mode, s_latest, s_older, s_values, s_drone_id, s_battery, s_position, s_rotation;

/* The parser protocol/_speedups.c lends (reportnumbers.h), for a newest report the engine's
 * intake kept as its datagram, and the table's index of the two fields drawn; found on first need. */
static const ReportParser *parser;
static const char *const drawn_fields[2] = {"position_m", "rotation_rad"};
static int drawn_index[2];

/* DroneRecord._older's reading of `name`: a new reference, or NULL (no exception) where there is none. */
static PyObject *older_reading(PyObject *drone, SlotName *name)
{
    PyObject *older = slot_get(drone, &s_older);
    if (older == NULL)
        return NULL;
    PyObject *kept = PyDict_Check(older) ? PyDict_GetItemWithError(older, name->name) : NULL;
    PyObject *values = kept != NULL ? slot_get(kept, &s_values) : NULL;
    Py_DECREF(older);
    return values;
}

/* DroneRecord.reading(name) for a newest report held as an object (or none): a new reference, or
 * NULL (no exception) where there is none. */
static PyObject *reading(PyObject *drone, PyObject *latest, SlotName *name)
{
    if (latest != Py_None) {
        PyObject *values = slot_get(latest, name);
        if (values == NULL || values != Py_None)
            return values;
        Py_DECREF(values);
    }
    return older_reading(drone, name);
}

/* Three numbers of a reading into `out`; 0 where it is not three numbers (no exception left). */
static int three(PyObject *values, double out[3])
{
    if (values == NULL || values == Py_None)
        return 0;
    PyObject *items = PySequence_Fast(values, "");
    if (items == NULL) {
        PyErr_Clear();
        return 0;
    }
    int ok = PySequence_Fast_GET_SIZE(items) == 3;
    for (Py_ssize_t k = 0; ok && k < 3; k++) {
        out[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(items, k));
        if (out[k] == -1.0 && PyErr_Occurred()) {
            PyErr_Clear();
            ok = 0;
        }
    }
    Py_DECREF(items);
    return ok;
}

/* The two drawn fields into row[3..8] — position, then rotation (level where it has none) —
 * from the newest report kept as its datagram, parsed once, or, for a field it lacks, from
 * `_older`; 1 if the drone has a position, 0 if not, -1 on an error. */
static int datagram_pose(PyObject *drone, PyObject *data, double row[COLUMNS])
{
    if (parser == NULL && (parser = open_report_parser(drawn_fields, 2, drawn_index)) == NULL)
        return -1;
    ReportNumbers numbers;
    if (!parser->parse(PyBytes_AS_STRING(data), PyBytes_GET_SIZE(data), &numbers)) {
        PyErr_SetString(PyExc_ValueError, "rows: a kept report is not a canonical sensor report");
        return -1;
    }
    for (int field = 0; field < 2; field++) {
        int index = drawn_index[field], ok = numbers.counts[index] == 3;
        double *out = row + 3 + 3 * field;
        if (numbers.counts[index]) {
            for (int k = 0; ok && k < 3; k++)
                out[k] = numbers.values[index][k];
        } else {
            PyObject *values = older_reading(drone, field ? &s_rotation : &s_position);
            if (values == NULL && PyErr_Occurred())
                return -1;
            ok = three(values, out);
            Py_XDECREF(values);
        }
        if (!ok && !field)
            return 0;
        if (!ok)
            out[0] = out[1] = out[2] = 0.0;
    }
    return 1;
}

/* datagram_pose() for a newest report held as an object (or none). */
static int object_pose(PyObject *drone, PyObject *latest, double row[COLUMNS])
{
    PyObject *position = reading(drone, latest, &s_position);
    if (position == NULL && PyErr_Occurred())
        return -1;
    int drawn = three(position, row + 3);
    Py_XDECREF(position);
    if (!drawn)
        return 0;
    PyObject *rotation = reading(drone, latest, &s_rotation);
    if (rotation == NULL && PyErr_Occurred())
        return -1;
    if (!three(rotation, row + 6))
        row[6] = row[7] = row[8] = 0.0;
    Py_XDECREF(rotation);
    return 1;
}

/* One drone's row into `row`; 1 if it is drawn, 0 if not, -1 on an error. */
static int drone_row(PyObject *drone, PyObject *modes, PyObject *gone, double row[COLUMNS])
{
    PyObject *mode = slot_get(drone, &s_mode);
    if (mode == NULL)
        return -1;
    Py_DECREF(mode); /* the modes are enum members: compared by identity only */
    if (mode == gone)
        return 0;
    PyObject *latest = slot_get(drone, &s_latest);
    if (latest == NULL)
        return -1;
    int drawn = PyBytes_CheckExact(latest) ? datagram_pose(drone, latest, row) : object_pose(drone, latest, row);
    Py_DECREF(latest);
    if (drawn <= 0)
        return drawn;
    row[1] = NAN;
    for (Py_ssize_t k = 0; k < PyTuple_GET_SIZE(modes); k++)
        if (PyTuple_GET_ITEM(modes, k) == mode)
            row[1] = (double)k;
    PyObject *id = slot_get(drone, &s_drone_id), *battery = slot_get(drone, &s_battery);
    int ok = id != NULL && battery != NULL;
    if (ok) {
        row[0] = PyLong_AsDouble(id);
        row[2] = battery == Py_None ? NAN : PyFloat_AsDouble(battery);
        ok = !PyErr_Occurred();
    }
    Py_XDECREF(id);
    Py_XDECREF(battery);
    return ok ? 1 : -1;
}

static PyObject *rows(PyObject *module, PyObject *args)
{
    PyObject *drones, *modes, *gone;
    if (!PyArg_ParseTuple(args, "OO!O", &drones, &PyTuple_Type, &modes, &gone))
        return NULL;
    PyObject *all = PySequence_Fast(drones, "rows: the drones must be iterable");
    if (all == NULL)
        return NULL;
    Py_ssize_t count = PySequence_Fast_GET_SIZE(all), drawn = 0;
    double *table = PyMem_Malloc((size_t)(count > 0 ? count : 1) * COLUMNS * sizeof(double));
    if (table == NULL) {
        Py_DECREF(all);
        return PyErr_NoMemory();
    }
    PyObject **items = PySequence_Fast_ITEMS(all);
    for (Py_ssize_t i = 0; i < count; i++) {
        int kept = drone_row(items[i], modes, gone, table + drawn * COLUMNS);
        if (kept < 0) {
            PyMem_Free(table);
            Py_DECREF(all);
            return NULL;
        }
        drawn += kept;
    }
    PyObject *result = PyBytes_FromStringAndSize((const char *)table, drawn * COLUMNS * (Py_ssize_t)sizeof(double));
    PyMem_Free(table);
    Py_DECREF(all);
    return result;
}

static PyMethodDef methods[] = {
    {"rows", rows, METH_VARARGS, "The drawable drones' id, mode index, battery, position and rotation."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_gather", NULL, -1, methods};

PyMODINIT_FUNC PyInit__gather(void)
{
    SlotName *names[] = {&s_mode, &s_latest, &s_older, &s_values, &s_drone_id, &s_battery, &s_position,
                         &s_rotation};
    const char *texts[] = {"mode", "_latest", "_older", "values", "drone_id", "battery_pct", "position_m",
                           "rotation_rad"};
    for (size_t k = 0; k < sizeof(names) / sizeof(names[0]); k++)
        if ((names[k]->name = PyUnicode_InternFromString(texts[k])) == NULL)
            return NULL;
    return PyModule_Create(&module);
}
