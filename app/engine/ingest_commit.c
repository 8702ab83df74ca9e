/* The changes a handled report makes (app/engine/_ingest.c read it and found it one to handle):
 * what Engine._on_report, SequenceTracker.observe, RttEstimator.measured, FleetEstimator.update,
 * ControlGroup.note_report and DroneRecord.store_report do, in their order. */

#include "ingest.h"

/* SequenceTracker.observe(seq): *fresh is 1 for a first, in-order or gap arrival, 0 for a stale
 * or duplicate one; 0, or -1 with an exception. */
static int observe(PyObject *tracker, long long seq, int *fresh)
{
    if (add_long(tracker, N_RECEIVED, 1) < 0)
        return -1;
    PyObject *newest = get_attr(tracker, N_NEWEST);
    if (newest == NULL)
        return -1;
    *fresh = 1;
    if (newest == Py_None) {
        Py_DECREF(newest);
        return set_long(tracker, N_NEWEST, seq);
    }
    long long before = PyLong_AsLongLong(newest);
    Py_DECREF(newest);
    if (before == -1 && PyErr_Occurred())
        return -1;
    long long delta = seq_delta(seq, before);
    if (delta == 0) {
        *fresh = 0;
        return add_long(tracker, N_DUPLICATES_T, 1);
    }
    if (delta < 0) {
        long long lost;
        *fresh = 0;
        int found = add_long(tracker, N_STALE_T, 1) < 0 ? -1 : get_long(tracker, N_LOST, &lost);
        if (found == LEAVE)
            PyErr_SetString(PyExc_TypeError, "SequenceTracker._lost is not an int");
        if (found != 0)
            return -1;
        if (lost > 0 && (set_long(tracker, N_LOST, lost - 1) < 0 || add_long(tracker, N_RECOVERED, 1) < 0))
            return -1;
        return 0;
    }
    if (set_long(tracker, N_NEWEST, seq) < 0)
        return -1;
    return delta > 1 ? add_long(tracker, N_LOST, delta - 1) : 0;
}

static int get_double(PyObject *object, int name, double *out)
{
    PyObject *value = get_attr(object, name);
    if (value == NULL)
        return -1;
    *out = PyFloat_AsDouble(value);
    Py_DECREF(value);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

/* The round trip's smoothed value and variation after a report, where it measured one. */
typedef struct {
    int known;
    double smoothed_ms, variation_ms;
} Measured;

/* RttEstimator.measured(sent_s, held_ms, now_s); `measured` gets the new smoothed values. */
static int measure(PyObject *rtt, double sent_s, long long held_ms, double now_s, Measured *measured)
{
    double sample = (now_s - sent_s) * 1000.0 - (double)held_ms;
    sample = sample > 0.0 ? sample : 0.0; /* max(0.0, sample), NaN included */
    if (set_double(rtt, N_LAST_MS, sample) < 0)
        return -1;
    PyObject *smoothed = get_attr(rtt, N_SMOOTHED);
    if (smoothed == NULL)
        return -1;
    if (smoothed == Py_None) {
        Py_DECREF(smoothed);
        *measured = (Measured){1, sample, sample / 2.0};
        return set_double(rtt, N_SMOOTHED, sample) < 0 || set_double(rtt, N_VARIATION, sample / 2.0) < 0 ? -1 : 0;
    }
    double mean = PyFloat_AsDouble(smoothed), variation, alpha, beta;
    Py_DECREF(smoothed);
    if ((mean == -1.0 && PyErr_Occurred()) || get_double(rtt, N_VARIATION, &variation) < 0
        || get_double(rtt, N_ALPHA, &alpha) < 0 || get_double(rtt, N_BETA, &beta) < 0)
        return -1;
    variation += beta * (fabs(sample - mean) - variation);
    mean += alpha * (sample - mean);
    *measured = (Measured){1, mean, variation};
    return set_double(rtt, N_VARIATION, variation) < 0 || set_double(rtt, N_SMOOTHED, mean) < 0 ? -1 : 0;
}

/* The echo's round trip, once per command (OutboundLog.take_sent_s, then measure). */
static int echo_round_trip(Batch *batch, Report *report, PyObject *rtt, Measured *measured)
{
    Group *group = report->group;
    Py_ssize_t at = report->slot * group->ring + (Py_ssize_t)(report->numbers.echo_seq % group->ring);
    long long *sent_seq = (long long *)group->ring_seq->buf + at;
    if (*sent_seq != report->numbers.echo_seq)
        return 0;
    *sent_seq = NO_SEQ;
    return measure(rtt, ((double *)group->ring_s->buf)[at], report->numbers.held_ms, batch->now_s, measured);
}

/* FleetEstimator.update: the report into the inbox unless an older one than the slot's newest. */
static int estimator_update(Batch *batch, Report *report)
{
    Group *group = report->group;
    if (report->numbers.seq >= 0) {
        PyObject *newest = PyList_GET_ITEM(group->newest_seq, report->slot);
        if (newest != Py_None) {
            long long before = PyLong_AsLongLong(newest);
            if (before == -1 && PyErr_Occurred())
                return -1;
            if (seq_delta(report->numbers.seq, before) <= 0)
                return 0;
        }
        PyObject *seq = PyLong_FromLongLong(report->numbers.seq);
        if (seq == NULL)
            return -1;
        PyList_SetItem(group->newest_seq, report->slot, seq); /* steals the reference */
    }
    PyObject *entry = PyTuple_Pack(2, report->data, batch->now);
    if (entry == NULL)
        return -1;
    int failed = PyDict_SetItem(group->inbox, report->slot_object, entry);
    Py_DECREF(entry);
    return failed;
}

/* The round trip's smoothed value (0 before the first) and variation: as just measured, or read. */
static int round_trip_of(PyObject *rtt, const Measured *measured, double *delay_ms, double *jitter_ms)
{
    if (measured->known) {
        *delay_ms = measured->smoothed_ms;
        *jitter_ms = measured->variation_ms;
        return 0;
    }
    PyObject *smoothed = get_attr(rtt, N_SMOOTHED);
    if (smoothed == NULL)
        return -1;
    *delay_ms = smoothed == Py_None ? 0.0 : PyFloat_AsDouble(smoothed);
    Py_DECREF(smoothed);
    return (*delay_ms == -1.0 && PyErr_Occurred()) || get_double(rtt, N_VARIATION, jitter_ms) < 0 ? -1 : 0;
}

/* ControlGroup.note_report: the slot has a state, is fresh, and its round trip and jitter. */
static int note_report(Report *report, PyObject *rtt, const Measured *measured)
{
    Group *group = report->group;
    double delay_ms, jitter_ms;
    if (round_trip_of(rtt, measured, &delay_ms, &jitter_ms) < 0)
        return -1;
    Py_ssize_t slot = report->slot;
    ((char *)group->has_state->buf)[slot] = 1;
    ((char *)group->fresh->buf)[slot] = 1;
    ((double *)group->delay->buf)[slot] = delay_ms / 1000.0;
    ((double *)group->jitter->buf)[slot] = jitter_ms / 1000.0;
    return 0;
}

/* DroneRecord.store_report (the report carries the sensors the last one did; it is kept as its
 * datagram), then the pending set. */
static int store(Batch *batch, Report *report)
{
    PyObject *drone = report->drone;
    if (set_attr(drone, N_LATEST, report->data) < 0
        || set_attr(drone, N_LATEST_S, batch->now) < 0
        || set_attr(drone, N_LATEST_LACKS, report->lacks) < 0)
        return -1;
    if (report->numbers.battery >= 0 && set_double(drone, N_BATTERY, (double)report->numbers.battery) < 0)
        return -1;
    if (set_long(drone, N_REPORTS, report->reports + 1) < 0)
        return -1;
    if (batch->pending == Py_None)
        return 0;
    PyObject *airframe = report->group->airframe;
    PyObject *slots = PyDict_GetItemWithError(batch->pending, airframe);
    if (slots == NULL) {
        if (PyErr_Occurred())
            return -1;
        slots = PySet_New(NULL);
        if (slots == NULL)
            return -1;
        int failed = PyDict_SetItem(batch->pending, airframe, slots);
        Py_DECREF(slots); /* the dict holds it */
        if (failed < 0)
            return -1;
    }
    return PySet_Add(slots, report->slot_object);
}

int commit_report(Batch *batch, Report *report)
{
    PyObject *drone = report->drone;
    PyObject *link = get_attr(drone, N_LINK);
    if (link == NULL)
        return -1;
    int fresh = 1, failed = 0;
    if (report->numbers.seq >= 0) {
        PyObject *tracker = get_attr(drone, N_INBOUND_SEQ);
        failed = tracker == NULL || observe(tracker, report->numbers.seq, &fresh) < 0;
        Py_XDECREF(tracker);
    }
    if (!failed && !fresh) {
        batch->stale++;
        failed = add_long(link, N_STALE, 1) < 0;
    } else if (!failed) {
        batch->touched++;
        failed = set_attr(drone, N_LAST_SEEN, batch->now) < 0 || add_long(link, N_PACKETS_IN, 1) < 0;
    }
    Py_DECREF(link);
    if (failed || !fresh)
        return failed ? -1 : 0;
    PyObject *rtt = get_attr(drone, N_RTT);
    if (rtt == NULL)
        return -1;
    Measured measured = {0, 0.0, 0.0};
    failed = (report->numbers.echo_seq >= 0 && echo_round_trip(batch, report, rtt, &measured) < 0)
             || estimator_update(batch, report) < 0 || note_report(report, rtt, &measured) < 0;
    Py_DECREF(rtt);
    return failed ? -1 : store(batch, report);
}
