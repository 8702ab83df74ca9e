/* The checks of a batch's slots shared by the compiled control modules (_cascade.c, _replay.c):
 * every slot within the capacity, and — where a kernel writes each slot's state as it goes, which
 * numpy's fancy assignment does not do for a slot named twice — none named twice. */

#ifndef DUMBDRONE_SLOTS_H
#define DUMBDRONE_SLOTS_H

#include <Python.h>

/* 1 when every slot is within [0, cap), else 0 with a ValueError naming `who` set. */
static inline int slots_in_range(const Py_ssize_t *slots, Py_ssize_t n, Py_ssize_t cap, const char *who)
{
    for (Py_ssize_t row = 0; row < n; row++)
        if (slots[row] < 0 || slots[row] >= cap) {
            PyErr_Format(PyExc_ValueError, "%s: a slot is out of range", who);
            return 0;
        }
    return 1;
}

/* 1 when every slot is in range and none repeats, 0 when one repeats, -1 (exception set) else. */
static inline int distinct_slots(const Py_ssize_t *slots, Py_ssize_t n, Py_ssize_t cap, const char *who)
{
    if (!slots_in_range(slots, n, cap, who))
        return -1;
    unsigned char *seen = PyMem_Calloc((size_t)cap / 8 + 1, 1);
    if (seen == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    int distinct = 1;
    for (Py_ssize_t row = 0; row < n && distinct; row++) {
        Py_ssize_t slot = slots[row];
        distinct = !(seen[slot / 8] & (1u << (slot % 8)));
        seen[slot / 8] |= (unsigned char)(1u << (slot % 8));
    }
    PyMem_Free(seen);
    return distinct;
}

#endif
