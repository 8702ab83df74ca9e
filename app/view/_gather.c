/* The 3D view's pass over the drone records, compiled (app/view/fleet.py, _flat_readings).
 *
 * rows(drones, modes, gone) reads, for each record of `drones` (any iterable of DroneRecord)
 * whose mode is not `gone` and whose last position reading has three values, what _flat_readings
 * reads — id, the index of its mode in `modes` (a tuple of the modes in colour order, matched by
 * identity), battery % (NaN for none), position (3), rotation (3; level where it has none) — and
 * returns them as the bytes of a (rows, 9) float64 array. A reading is the newest report's field,
 * else the one kept in `_older` (DroneRecord.reading); a newest report kept as its datagram is read
 * by the parser protocol/_speedups.c lends (reportnumbers.h). */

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

/* Field `name` (s_position or s_rotation) of a kept datagram as a tuple: a new reference, or NULL
 * (no exception) where the report lacks it, or NULL with an exception. */
static PyObject *datagram_field(PyObject *data, SlotName *name)
{
    if (parser == NULL && (parser = open_report_parser(drawn_fields, 2, drawn_index)) == NULL)
        return NULL;
    int index = drawn_index[name == &s_rotation];
    ReportNumbers numbers;
    if (!parser->parse(PyBytes_AS_STRING(data), PyBytes_GET_SIZE(data), &numbers)) {
        PyErr_SetString(PyExc_ValueError, "rows: a kept report is not a canonical sensor report");
        return NULL;
    }
    if (!numbers.counts[index])
        return NULL;
    PyObject *values = PyTuple_New(numbers.counts[index]);
    for (int k = 0; values != NULL && k < numbers.counts[index]; k++) {
        PyObject *item = PyFloat_FromDouble(numbers.values[index][k]);
        if (item == NULL)
            Py_CLEAR(values);
        else
            PyTuple_SET_ITEM(values, k, item);
    }
    return values;
}

/* DroneRecord.reading(name): a new reference, or NULL (no exception) where there is none. */
static PyObject *reading(PyObject *drone, SlotName *name)
{
    PyObject *latest = slot_get(drone, &s_latest);
    if (latest == NULL)
        return NULL;
    if (PyBytes_CheckExact(latest)) {
        PyObject *values = datagram_field(latest, name);
        Py_DECREF(latest);
        if (values != NULL || PyErr_Occurred())
            return values;
    } else if (latest != Py_None) {
        PyObject *values = slot_get(latest, name);
        Py_DECREF(latest);
        if (values == NULL || values != Py_None)
            return values;
        Py_DECREF(values);
    } else {
        Py_DECREF(latest);
    }
    PyObject *older = slot_get(drone, &s_older);
    if (older == NULL)
        return NULL;
    PyObject *kept = PyDict_Check(older) ? PyDict_GetItemWithError(older, name->name) : NULL;
    PyObject *values = kept != NULL ? slot_get(kept, &s_values) : NULL;
    Py_DECREF(older);
    return values;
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

/* One drone's row into `row`; 1 if it is drawn, 0 if not, -1 on an error. */
static int drone_row(PyObject *drone, PyObject *modes, PyObject *gone, double row[COLUMNS])
{
    PyObject *mode = slot_get(drone, &s_mode);
    if (mode == NULL)
        return -1;
    Py_DECREF(mode); /* the modes are enum members: compared by identity only */
    if (mode == gone)
        return 0;
    PyObject *position = reading(drone, &s_position);
    if (position == NULL && PyErr_Occurred())
        return -1;
    int drawn = three(position, row + 3);
    Py_XDECREF(position);
    if (!drawn)
        return 0;
    PyObject *rotation = reading(drone, &s_rotation);
    if (rotation == NULL && PyErr_Occurred())
        return -1;
    if (!three(rotation, row + 6))
        row[6] = row[7] = row[8] = 0.0;
    Py_XDECREF(rotation);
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
