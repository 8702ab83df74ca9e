/* A canonical sensor report as numbers, as protocol/_speedups.c's parser reads it. */

#ifndef DUMBDRONE_REPORTNUMBERS_H
#define DUMBDRONE_REPORTNUMBERS_H

#define REPORT_MAX_SENSORS 16
#define REPORT_MAX_ARITY 4

/* The integer fields are -1 where absent; a sensor's count is 0 where the report lacks it. The
 * sensors are in the table's order (protocol/sensors.py). */
typedef struct {
    long long seq, echo_seq, held_ms, battery;
    int counts[REPORT_MAX_SENSORS];
    double values[REPORT_MAX_SENSORS][REPORT_MAX_ARITY];
} ReportNumbers;

#endif
