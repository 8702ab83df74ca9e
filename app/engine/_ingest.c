/* The engine's handling of a batch of sensor reports, the common case in C (app/engine/ingest.py).
 *
 * ingest(datagrams, senders, start, now_s, by_address, groups, pending, low_battery_pct, lost_mode)
 * handles datagrams[start], datagrams[start + 1], ... as Engine.on_datagram would — decode,
 * sequence check, touch, round trip from the echo, estimator inbox, the group's report arrays, the
 * drone's last report, the compute-on-report pending set — for as long as each is a report that
 * path would handle with nothing else to do: a canonical report from a registered drone that is
 * not lost, has reported before, is not short of battery, and carries the sensors its last report
 * did. It stops at the first datagram that is anything else, before touching anything of it, and
 * returns (index of that datagram or len(datagrams), handled, touched, stale): the caller hands
 * that one to Engine.on_datagram and calls again after it, so every datagram is handled in the
 * order it came. `touched` counts the reports that were not stale (the engine's `_heard`), `stale`
 * those that were (stale or duplicate, counted by the engine).
 *
 * A report is read by the parser protocol/_speedups.c lends (reportnumbers.h: the decoder's own
 * grammar and conversions) and is never built as a SensorReport: the estimator's inbox and the
 * drone's last report keep the datagram itself, which app/control/_inbox.c, DroneRecord and the 3D
 * view read as the report it is. The mask of the sensors it lacks is the one
 * DroneRecord.store_report keeps (app/control/_inbox.c's absent_mask).
 *
 * `groups` is a sequence of (airframe, ring_seq, ring_s, newest_seq, inbox, has_state, fresh,
 * delay_s, jitter_s) per control group: the outbound log's send-time ring (int64 and float64,
 * (capacity, ring)), the estimator's newest sequence numbers (a list) and inbox (a dict), and the
 * group's report arrays (bool, bool, float64, float64, (capacity,)). */

#include "ingest.h"

const char *name_text[NAMES] = {
    "mode", "reports", "airframe", "slot", "battery_pct", "_latest", "_latest_s", "_latest_lacks",
    "inbound_seq", "_newest", "_received", "_stale", "_duplicates", "_lost", "_recovered", "link", "stale",
    "packets_in", "last_seen_s", "rtt", "smoothed_ms", "variation_ms", "last_ms", "_alpha", "_beta"};
SlotName slot_names[NAMES];

/* The arrays' buffers, kept from one call to the next while the caller passes the same arrays
 * (a kept buffer holds its array, so the same pointer is the same array): acquiring 18 of them
 * anew on every call cost more than the reports of a small batch. */
static Py_buffer kept[MAX_GROUPS][6];

/* `view` for `array`: the kept one, or a new one checked for its element size and shape. */
static int open_buffer(PyObject *array, Py_buffer *view, Py_ssize_t itemsize, int ndim)
{
    if (view->obj == array)
        return 0;
    if (view->obj != NULL)
        PyBuffer_Release(view);
    if (PyObject_GetBuffer(array, view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    if (view->itemsize != itemsize || view->ndim != ndim) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_TypeError, "a group array has the wrong element size or shape");
        return -1;
    }
    return 0;
}

static int open_group(Group *group, Py_buffer *views, PyObject *entry)
{
    PyObject *arrays[6];
    if (!PyTuple_Check(entry)
        || !PyArg_ParseTuple(entry, "OOOO!O!OOOO", &group->airframe, &arrays[0], &arrays[1], &PyList_Type,
                             &group->newest_seq, &PyDict_Type, &group->inbox, &arrays[2], &arrays[3],
                             &arrays[4], &arrays[5])) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "a group must be a tuple");
        return -1;
    }
    static const Py_ssize_t itemsizes[6] = {8, 8, 1, 1, 8, 8};
    static const int dimensions[6] = {2, 2, 1, 1, 1, 1};
    for (int which = 0; which < 6; which++)
        if (open_buffer(arrays[which], &views[which], itemsizes[which], dimensions[which]) < 0)
            return -1;
    group->ring_seq = &views[0];
    group->ring_s = &views[1];
    group->has_state = &views[2];
    group->fresh = &views[3];
    group->delay = &views[4];
    group->jitter = &views[5];
    Py_ssize_t capacity = views[0].shape[0];
    group->ring = views[0].shape[1];
    if (views[1].shape[0] < capacity || views[1].shape[1] != group->ring || group->ring < 1) {
        PyErr_SetString(PyExc_ValueError, "the send-time rings differ in shape");
        return -1;
    }
    Py_ssize_t sizes[5] = {PyList_GET_SIZE(group->newest_seq), views[2].shape[0], views[3].shape[0],
                           views[4].shape[0], views[5].shape[0]};
    for (int which = 0; which < 5; which++)
        capacity = sizes[which] < capacity ? sizes[which] : capacity;
    group->capacity = capacity;
    return 0;
}

static int open_groups(Batch *batch, PyObject *groups)
{
    PyObject *sequence = PySequence_Fast(groups, "groups must be a sequence");
    if (sequence == NULL)
        return -1;
    Py_ssize_t count = PySequence_Fast_GET_SIZE(sequence);
    int failed = count > MAX_GROUPS;
    if (failed)
        PyErr_SetString(PyExc_ValueError, "too many groups");
    for (Py_ssize_t index = 0; index < count && !failed; index++)
        failed = open_group(&batch->groups[index], kept[index], PySequence_Fast_GET_ITEM(sequence, index)) < 0;
    batch->group_count = failed ? 0 : (int)count;
    Py_DECREF(sequence); /* the caller's list keeps the tuples, and so the borrowed fields, alive */
    return failed ? -1 : 0;
}

static Group *group_of(Batch *batch, PyObject *airframe)
{
    for (int index = 0; index < batch->group_count; index++)
        if (batch->groups[index].airframe == airframe)
            return &batch->groups[index];
    return NULL;
}

/* The drone's side of read_report: LEAVE unless it is one the fast path handles. */
static int read_drone(Batch *batch, Report *report)
{
    PyObject *mode = get_attr(report->drone, N_MODE);
    if (mode == NULL)
        return -1;
    Py_DECREF(mode); /* compared by identity only */
    if (mode == batch->lost_mode)
        return LEAVE;
    int found = get_long(report->drone, N_REPORTS, &report->reports);
    if (found != 0 || report->reports <= 0)
        return found < 0 ? -1 : LEAVE;
    PyObject *airframe = get_attr(report->drone, N_AIRFRAME);
    if (airframe == NULL)
        return -1;
    report->group = group_of(batch, airframe);
    Py_DECREF(airframe);
    if (report->group == NULL)
        return LEAVE;
    report->slot_object = get_attr(report->drone, N_SLOT);
    if (report->slot_object == NULL)
        return -1;
    report->slot = PyLong_CheckExact(report->slot_object) ? PyLong_AsSsize_t(report->slot_object) : -1;
    if (report->slot == -1 && PyErr_Occurred())
        PyErr_Clear();
    return report->slot >= 0 && report->slot < report->group->capacity ? 0 : LEAVE;
}

/* The parser protocol/_speedups.c lends (reportnumbers.h), and the table's index of each sensor
 * DroneRecord.store_report's mask tells apart, in the mask's bit order (app/control/_inbox.c's
 * absent_mask: gyro 1, accel 2, gps 4, position 8, rotation 16, baro 32); found on first need. */
static const ReportParser *parser;
static int mask_index[6];
static const char *const mask_fields[6] = {"gyro_rad_s", "accel_m_s2", "gps", "position_m", "rotation_rad",
                                           "baro_atm"};

/* The report's own fields: LEAVE for a sequence number or echo outside the wire's range. */
static int read_fields(Report *report)
{
    const ReportNumbers *numbers = &report->numbers;
    if (numbers->seq >= SEQ_MODULUS)
        return LEAVE;
    if (numbers->echo_seq >= 0 && (numbers->echo_seq >= SEQ_MODULUS || numbers->held_ms < 0
                                   || numbers->held_ms > SEQ_MODULUS))
        return LEAVE;
    return 0;
}

/* LEAVE where the battery, after this report, would be below the threshold (the engine lands it). */
static int battery_low(Batch *batch, Report *report)
{
    if (report->numbers.battery >= 0)
        return (double)report->numbers.battery >= batch->low_battery_pct ? 0 : LEAVE;
    PyObject *stored = get_attr(report->drone, N_BATTERY);
    if (stored == NULL)
        return -1;
    int low = 0;
    if (stored != Py_None) {
        double percent = PyFloat_AsDouble(stored);
        if (percent == -1.0 && PyErr_Occurred()) {
            PyErr_Clear();
            low = LEAVE;
        }
        low = low || !(percent >= batch->low_battery_pct) ? LEAVE : 0;
    }
    Py_DECREF(stored);
    return low;
}

/* LEAVE where the report lacks other sensors than the drone's last (its readings are kept apart). */
static int lacks_changed(Report *report)
{
    long mask = 0;
    for (int bit = 0; bit < 6; bit++)
        if (!report->numbers.counts[mask_index[bit]])
            mask |= 1L << bit;
    report->lacks = PyLong_FromLong(mask);
    if (report->lacks == NULL)
        return -1;
    PyObject *latest = get_attr(report->drone, N_LATEST);
    if (latest == NULL)
        return -1;
    Py_DECREF(latest);
    if (latest == Py_None)
        return 0;
    PyObject *before = get_attr(report->drone, N_LATEST_LACKS);
    if (before == NULL)
        return -1;
    int same = PyObject_RichCompareBool(report->lacks, before, Py_EQ);
    Py_DECREF(before);
    return same < 0 ? -1 : same ? 0 : LEAVE;
}

/* Fill `report` for datagram `data` from `sender`; 0 when the fast path handles it, else LEAVE
 * (or -1 with an exception). Nothing is changed here. */
static int read_report(Batch *batch, PyObject *data, PyObject *sender, Report *report)
{
    if (!PyBytes_CheckExact(data) || PyBytes_GET_SIZE(data) < 1 || PyBytes_AS_STRING(data)[0] != 'S')
        return LEAVE;
    report->drone = PyDict_GetItemWithError(batch->by_address, sender);
    if (report->drone == NULL)
        return PyErr_Occurred() ? -1 : LEAVE;
    int outcome = read_drone(batch, report);
    if (outcome != 0)
        return outcome;
    /* what the general path would not decode the same way (it says why it is malformed) */
    if (!parser->parse(PyBytes_AS_STRING(data), PyBytes_GET_SIZE(data), &report->numbers))
        return LEAVE;
    report->data = data;
    outcome = read_fields(report);
    if (outcome == 0)
        outcome = battery_low(batch, report);
    if (outcome == 0)
        outcome = lacks_changed(report);
    return outcome;
}

/* One datagram: 0 handled, LEAVE for Engine.on_datagram, -1 with an exception. */
static int handle(Batch *batch, PyObject *data, PyObject *sender)
{
    Report report = {0};
    int outcome = read_report(batch, data, sender, &report);
    if (outcome == 0)
        outcome = commit_report(batch, &report);
    if (outcome == 0)
        batch->handled++;
    Py_XDECREF(report.lacks);
    Py_XDECREF(report.slot_object);
    return outcome;
}

static PyObject *ingest(PyObject *module, PyObject *args)
{
    PyObject *datagrams, *senders, *groups;
    Py_ssize_t start;
    Batch batch = {0};
    if (!PyArg_ParseTuple(args, "O!O!nO!O!OOdO", &PyList_Type, &datagrams, &PyList_Type, &senders, &start,
                          &PyFloat_Type, &batch.now, &PyDict_Type, &batch.by_address, &groups, &batch.pending,
                          &batch.low_battery_pct, &batch.lost_mode))
        return NULL;
    if (parser == NULL && (parser = open_report_parser(mask_fields, 6, mask_index)) == NULL)
        return NULL;
    Py_ssize_t count = PyList_GET_SIZE(datagrams);
    if (PyList_GET_SIZE(senders) != count || start < 0 || start > count) {
        PyErr_SetString(PyExc_ValueError, "datagrams and senders differ in length, or start is out of range");
        return NULL;
    }
    if (batch.pending != Py_None && !PyDict_Check(batch.pending)) {
        PyErr_SetString(PyExc_TypeError, "pending must be a dict or None");
        return NULL;
    }
    batch.now_s = PyFloat_AS_DOUBLE(batch.now);
    if (open_groups(&batch, groups) < 0)
        return NULL;
    Py_ssize_t index = start;
    for (; index < count; index++) {
        int outcome = handle(&batch, PyList_GET_ITEM(datagrams, index), PyList_GET_ITEM(senders, index));
        if (outcome < 0)
            return NULL;
        if (outcome == LEAVE)
            break;
    }
    return Py_BuildValue("nnnn", index, batch.handled, batch.touched, batch.stale);
}

static PyMethodDef methods[] = {
    {"ingest", ingest, METH_VARARGS, "Handle a batch of sensor reports as Engine.on_datagram does, while it can."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_ingest", NULL, -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__ingest(void)
{
    for (int name = 0; name < NAMES; name++) {
        slot_names[name].name = PyUnicode_InternFromString(name_text[name]);
        if (slot_names[name].name == NULL)
            return NULL;
    }
    return PyModule_Create(&module_def);
}
