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

/* The parser, or NULL with an ImportError (no compiled decoder). */
static inline const ReportParser *import_report_parser(void)
{
    return (const ReportParser *)PyCapsule_Import(REPORT_PARSER_CAPSULE, 0);
}

#endif
