/* numpy's element rules for doubles, shared by the compiled control paths (_fold.c, _pidstep.c,
 * _replay.c), so each gives what the numpy code it replaces gives. */

#ifndef DUMBDRONE_NPMATH_H
#define DUMBDRONE_NPMATH_H

#include <float.h>
#include <math.h>

/* np.mod: the remainder with the divisor's sign (a zero one carries the divisor's sign too). */
static inline double np_mod(double a, double b)
{
    double mod = fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0) != (mod < 0))
            mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* np.maximum / np.minimum: a NaN on either side gives NaN. */
static inline double np_maximum(double a, double b) { return isnan(a) || isnan(b) ? NAN : (a > b ? a : b); }
static inline double np_minimum(double a, double b) { return isnan(a) || isnan(b) ? NAN : (a < b ? a : b); }

/* np.minimum(np.maximum(value, low), high): within [low, high], a NaN on any side giving NaN. */
static inline double bound(double value, double low, double high)
{
    return np_minimum(np_maximum(value, low), high);
}

/* np.nan_to_num(value, nan=nan, posinf=posinf): −inf becomes the most negative finite double. */
static inline double np_nan_to_num(double value, double nan, double posinf)
{
    if (isnan(value))
        return nan;
    if (isinf(value))
        return value > 0 ? posinf : -DBL_MAX;
    return value;
}

/* frames.rows_finite of one row of three: whether their sum, in column order, is finite. */
static inline int rows_finite3(const double *v)
{
    double total = v[0];
    total += v[1];
    total += v[2];
    return isfinite(total);
}

/* frames.wrap_angle: into [0, 2π). */
static inline double np_wrap_angle(double angle)
{
    double wrapped = np_mod(angle, 2.0 * M_PI);
    return wrapped >= 2.0 * M_PI ? 0.0 : wrapped;
}

#endif
