/* What app/engine/_ingest.c and ingest_commit.c share: the names they read, the batch, a report. */

#ifndef DUMBDRONE_INGEST_H
#define DUMBDRONE_INGEST_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define SEQ_MODULUS 4294967296LL
#define SEQ_HALF 2147483648LL
#define NO_SEQ (-1LL)
#define MAX_GROUPS 16
#define LEAVE 1

enum {
    N_MODE, N_REPORTS, N_AIRFRAME, N_SLOT, N_BATTERY, N_LATEST, N_LATEST_S, N_LATEST_LACKS, N_SEQ, N_ECHO,
    N_COMMAND_SEQ, N_HELD_MS, N_INBOUND_SEQ, N_NEWEST, N_RECEIVED, N_STALE_T, N_DUPLICATES_T, N_LOST,
    N_RECOVERED, N_LINK, N_STALE, N_PACKETS_IN, N_LAST_SEEN, N_RTT, N_SMOOTHED, N_VARIATION, N_LAST_MS,
    N_ALPHA, N_BETA, NAMES
};
extern const char *name_text[NAMES];
extern PyObject *names[NAMES];

typedef struct {
    PyObject *airframe, *newest_seq, *inbox; /* borrowed from the caller's tuple */
    Py_buffer *ring_seq, *ring_s, *has_state, *fresh, *delay, *jitter; /* kept from call to call */
    Py_ssize_t capacity, ring;
} Group;

typedef struct {
    PyObject *by_address, *pending, *decode, *report_type, *absent, *lost_mode, *now;
    double now_s, low_battery_pct;
    Group groups[MAX_GROUPS];
    int group_count;
    Py_ssize_t handled, touched, stale;
} Batch;

/* What a report and its drone are, read before anything is changed. */
typedef struct {
    PyObject *drone, *report, *lacks, *slot_object;
    Group *group;
    Py_ssize_t slot;
    long long reports, seq, command_seq, held_ms;
    int has_seq, has_echo;
    PyObject *battery, *seq_object; /* borrowed from the report: None or an int each */
} Report;

/* Attribute access by slot: a class's plain member (a __slots__ entry) with the generic attribute
 * rules (no __getattribute__, __getattr__ or __setattr__ of its own: not a frozen dataclass's
 * setting) is read and written at its offset, as PyObject_GetAttr and PyObject_SetAttr would reach
 * it through its member descriptor — without the lookups that cost more than the rest of a report.
 * The offsets are kept per name for the last two classes seen, with each class's version tag (a
 * change to a class or its bases changes the tag, and the next access looks again); anything else
 * goes the generic way, as does reading an unset slot (its AttributeError). */
#define SLOT_WAYS 2
typedef struct {
    PyTypeObject *type;
    unsigned int version;
    Py_ssize_t offset; /* 0: not a plain member to read: the generic way */
    int settable;      /* and to write (0 for a read-only member or a class's own __setattr__) */
} SlotWay;
extern SlotWay slot_ways[NAMES][SLOT_WAYS];

/* How objects of `type` hold `name`, looked up and kept: see slot_ways. */
const SlotWay *look_up_slot(PyTypeObject *type, int name);

static inline const SlotWay *slot_of(PyObject *object, int name)
{
    PyTypeObject *type = Py_TYPE(object);
    for (int way = 0; way < SLOT_WAYS; way++) {
        const SlotWay *kept = &slot_ways[name][way];
        if (kept->type == type && kept->version == type->tp_version_tag && kept->version != 0)
            return kept;
    }
    return look_up_slot(type, name);
}

/* PyObject_GetAttr(object, names[name]). */
static inline PyObject *get_attr(PyObject *object, int name)
{
    Py_ssize_t offset = slot_of(object, name)->offset;
    PyObject *value = offset ? *(PyObject **)((char *)object + offset) : NULL;
    return value != NULL ? Py_NewRef(value) : PyObject_GetAttr(object, names[name]);
}

/* PyObject_SetAttr(object, names[name], value), value not NULL. */
static inline int set_attr(PyObject *object, int name, PyObject *value)
{
    const SlotWay *way = slot_of(object, name);
    if (!way->settable)
        return PyObject_SetAttr(object, names[name], value);
    Py_ssize_t offset = way->offset;
    PyObject **at = (PyObject **)((char *)object + offset);
    PyObject *old = *at;
    *at = Py_NewRef(value);
    Py_XDECREF(old);
    return 0;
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
