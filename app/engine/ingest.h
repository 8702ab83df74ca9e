/* What app/engine/_ingest.c and ingest_commit.c share: the names they read, the batch, a report. */

#ifndef DUMBDRONE_INGEST_H
#define DUMBDRONE_INGEST_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "../slotattr.h"
#include "../../protocol/reportnumbers.h"

#define SEQ_MODULUS 4294967296LL
#define SEQ_HALF 2147483648LL
#define NO_SEQ (-1LL)
#define MAX_GROUPS 16
#define LEAVE 1

enum {
    N_MODE, N_REPORTS, N_AIRFRAME, N_SLOT, N_BATTERY, N_LATEST, N_LATEST_S, N_LATEST_LACKS, N_INBOUND_SEQ,
    N_NEWEST, N_RECEIVED, N_STALE_T, N_DUPLICATES_T, N_LOST, N_RECOVERED, N_LINK, N_STALE, N_PACKETS_IN,
    N_LAST_SEEN, N_RTT, N_SMOOTHED, N_VARIATION, N_LAST_MS, N_ALPHA, N_BETA, NAMES
};
extern const char *name_text[NAMES];
extern SlotName slot_names[NAMES];

typedef struct {
    PyObject *airframe, *newest_seq, *inbox; /* borrowed from the caller's tuple */
    Py_buffer *ring_seq, *ring_s, *has_state, *fresh, *delay, *jitter; /* kept from call to call */
    Py_ssize_t capacity, ring;
} Group;

typedef struct {
    PyObject *by_address, *pending, *lost_mode, *now;
    double now_s, low_battery_pct;
    Group groups[MAX_GROUPS];
    int group_count;
    Py_ssize_t handled, touched, stale;
} Batch;

/* What a report and its drone are, read before anything is changed. The report is its datagram
 * (`data`, borrowed from the batch) and the numbers the lent parser read of it. */
typedef struct {
    PyObject *drone, *data, *lacks, *slot_object;
    Group *group;
    Py_ssize_t slot;
    long long reports;
    ReportNumbers numbers; /* -1 for an absent sequence number, echo or battery */
} Report;

/* The names' attributes are reached by slot where they can be (../slotattr.h). */
static inline PyObject *get_attr(PyObject *object, int name)
{
    return slot_get(object, &slot_names[name]);
}

static inline int set_attr(PyObject *object, int name, PyObject *value)
{
    return slot_set(object, &slot_names[name], value);
}

static inline int get_long(PyObject *object, int name, long long *out)
{
    PyObject *value = get_attr(object, name);
    if (value == NULL)
        return -1;
    if (!PyLong_CheckExact(value)) {
        Py_DECREF(value);
        return LEAVE;
    }
    *out = PyLong_AsLongLong(value);
    Py_DECREF(value);
    if (*out == -1 && PyErr_Occurred()) {
        PyErr_Clear();
        return LEAVE;
    }
    return 0;
}

/* Set attribute `name` to `number`, a new reference it takes (NULL: the failed making of one). */
static inline int set_new(PyObject *object, int name, PyObject *number)
{
    if (number == NULL)
        return -1;
    int failed = set_attr(object, name, number);
    Py_DECREF(number);
    return failed;
}

static inline int set_long(PyObject *object, int name, long long value)
{
    return set_new(object, name, PyLong_FromLongLong(value));
}

static inline int add_long(PyObject *object, int name, long long amount)
{
    long long value;
    int found = get_long(object, name, &value);
    if (found != 0)
        return found < 0 ? -1 : (PyErr_SetString(PyExc_TypeError, "counter is not an int"), -1);
    return set_long(object, name, value + amount);
}

static inline int set_double(PyObject *object, int name, double value)
{
    return set_new(object, name, PyFloat_FromDouble(value));
}

static inline long long seq_delta(long long newer, long long older)
{
    long long diff = (newer - older) % SEQ_MODULUS;
    if (diff < 0)
        diff += SEQ_MODULUS;
    return diff >= SEQ_HALF ? diff - SEQ_MODULUS : diff;
}

/* Apply a report that read_report accepted; 0, or -1 with an exception. */
int commit_report(Batch *batch, Report *report);

#endif
