/* The number grammar of a sensor report (SPEC.md §2), for protocol/_speedups.c: a cursor over the
 * datagram, the integer fields' digits and the sensors' decimals, converted exactly as Python's
 * float() converts them. Included once, by _speedups.c. */

#ifndef DUMBDRONE_REPORTGRAMMAR_H
#define DUMBDRONE_REPORTGRAMMAR_H

#include <Python.h>
#include <string.h>

#define MAX_TOKEN 256

typedef struct {
    const char *p, *end;
} Cursor;

/* An unsigned integer of digits only, at most `maximum`; -1 if there is none or it is too big. */
static long long parse_uint(Cursor *c, unsigned long long maximum)
{
    const char *start = c->p;
    unsigned long long value = 0;
    while (c->p < c->end && *c->p >= '0' && *c->p <= '9') {
        value = value * 10 + (unsigned long long)(*c->p - '0');
        if (value > maximum)
            return -1;
        c->p++;
    }
    return c->p == start ? -1 : (long long)value;
}

/* float()'s conversion of the token [start, end) (already checked against the grammar). */
static int slow_number(const char *start, const char *end, double *out)
{
    char token[MAX_TOKEN];
    if (end - start >= MAX_TOKEN)
        return 0;
    memcpy(token, start, (size_t)(end - start));
    token[end - start] = '\0';
    *out = PyOS_string_to_double(token, NULL, NULL);
    if (*out == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        return 0;
    }
    return 1;
}

/* Powers of ten a double holds exactly. */
static const double exact_power_of_ten[] = {
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11,
    1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
};
#define MAX_EXACT_DIGITS 15  /* any integer of 15 digits is exact in a double */
#define MAX_EXACT_POWER 22

/* A number -?DIGIT+("."DIGIT+)? as a double in *out; 0 if the grammar does not match.
 * Where the digits (leading zeros aside) fit 15 and the decimals 22, the value is the exact
 * integer of its digits divided by an exact power of ten: one correctly rounded division, the
 * double float() gives (Clinger's fast path); otherwise PyOS_string_to_double, float()'s own. */
static int parse_number(Cursor *c, double *out)
{
    const char *start = c->p, *digits;
    unsigned long long mantissa = 0;
    int significant = 0, decimals = 0, negative = 0;
    if (c->p < c->end && *c->p == '-')
        c->p++, negative = 1;
    digits = c->p;
    for (; c->p < c->end && *c->p >= '0' && *c->p <= '9'; c->p++) {
        mantissa = mantissa * 10 + (unsigned long long)(*c->p - '0');
        significant += mantissa != 0;
    }
    if (c->p == digits)
        return 0;
    if (c->p < c->end && *c->p == '.') {
        digits = ++c->p;
        for (; c->p < c->end && *c->p >= '0' && *c->p <= '9'; c->p++, decimals++) {
            mantissa = mantissa * 10 + (unsigned long long)(*c->p - '0');
            significant += mantissa != 0;
        }
        if (c->p == digits)
            return 0;
    }
    if (significant <= MAX_EXACT_DIGITS && decimals <= MAX_EXACT_POWER) {
        double value = (double)mantissa / exact_power_of_ten[decimals];
        *out = negative ? -value : value;
        return 1;
    }
    return slow_number(start, c->p, out);
}

#endif
