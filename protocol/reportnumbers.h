/* A canonical sensor report as numbers, and the parser protocol/_speedups.c lends other compiled
 * modules (the engine's report intake, the estimator's inbox, the 3D view) through a capsule, so
 * that a report read on the fast path needs no Python objects: the same grammar, limits and
 * conversions as its decode_report, which builds its SensorReport from these very numbers. */

#ifndef DUMBDRONE_REPORTNUMBERS_H
#define DUMBDRONE_REPORTNUMBERS_H

#include <Python.h>

#define REPORT_MAX_SENSORS 16
#define REPORT_MAX_ARITY 4
#define REPORT_PARSER_CAPSULE "protocol._speedups.report_parser"

/* The integer fields are -1 where absent; a sensor's count is 0 where the report lacks it. The
 * sensors are in the table's order (protocol/sensors.py). */
typedef struct {
    long long seq, echo_seq, held_ms, battery;
    int counts[REPORT_MAX_SENSORS];
    double values[REPORT_MAX_SENSORS][REPORT_MAX_ARITY];
} ReportNumbers;

typedef struct {
    /* 1 and `out` filled for a canonical report (what decode_report decodes), else 0; never an
     * exception (0 too before protocol.fastpath configured the module). */
    int (*parse)(const char *data, Py_ssize_t size, ReportNumbers *out);
    /* The table's index of a SensorReport field ("position_m", …), or -1. */
    int (*sensor_index)(const char *field);
} ReportParser;

/* The parser, with indices[k] the table's index of fields[k]; NULL with an exception where there
 * is no compiled decoder or it has no such field. */
static inline const ReportParser *open_report_parser(const char *const fields[], int count, int indices[])
{
    const ReportParser *parser = (const ReportParser *)PyCapsule_Import(REPORT_PARSER_CAPSULE, 0);
    for (int k = 0; parser != NULL && k < count; k++)
        if ((indices[k] = parser->sensor_index(fields[k])) < 0) {
            PyErr_Format(PyExc_RuntimeError, "the report parser has no %s", fields[k]);
            parser = NULL;
        }
    return parser;
}

#endif
