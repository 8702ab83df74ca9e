/* The estimator's fold of new reports into each slot's state, compiled (app/control/estimator.py).
 *
 * fold() does, row by row, what FleetEstimator._fold_pending does for all rows with numpy: the
 * position and its low-passed velocity per axis (time between anchors from sequence numbers and
 * the learned report period, else arrival times), the gyro bias learned against the change of R,
 * the attitude (R, else the complementary filter of gyro and accelerometer) and the rates. The
 * operations and their order are numpy's, so the states agree but for libm's rounding of the
 * trigonometric functions.
 *
 * state: (capacity, 34) float64, updated in place at the given slots (unique); slots: (n,) intp;
 * inbound: (n, 14) float64 (inbox.py's columns); settings: the EstimatorSettings used. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "npmath.h"

enum { POSITION = 0, VELOCITY = 3, ROTATION = 6, RATES = 9, READ_AT = 12, ANCHOR = 13, ANCHOR_AT = 16,
       ANCHOR_SEQ = 19, GYRO_RAW = 22, GYRO_BIAS = 25, LAST_AT = 28, LAST_SEQ = 29, PERIOD = 30,
       ATTITUDE_AT = 31, ATTITUDE_SEQ = 32, BIAS_SAMPLES = 33, WIDTH = 34 };
enum { IN_POSITION = 0, IN_ROTATION = 3, IN_GYRO = 6, IN_ACCEL = 9, IN_TIME = 12, IN_SEQ = 13, IN_WIDTH = 14 };

#define SEQ_MODULUS 4294967296.0
#define BIAS_PRIOR 2.0 /* estimator.py's _BIAS_PRIOR */
#define HALF_SEQ 2147483648.0
#define TWO_PI (2.0 * M_PI)

typedef struct {
    double velocity_tau_s, min_velocity_dt_s, max_velocity_dt_s, attitude_tau_s, max_gyro_dt_s,
        gyro_bias_tau_s, gravity_m_s2;
} Settings;

static double seq_steps(double newer, double older)
{
    return np_mod(newer - older + HALF_SEQ, SEQ_MODULUS) - HALF_SEQ;
}

/* FleetEstimator._elapsed_s: learns the period, then the time since each axis' anchor. */
static void elapsed_s(double *b, const double *in, double now, double elapsed[3])
{
    double seq = in[IN_SEQ], period = b[PERIOD];
    double last_steps = seq_steps(seq, b[LAST_SEQ]);
    double sample = (now - b[LAST_AT]) / last_steps;
    if (last_steps > 0 && last_steps < 20 && sample > 0.2 * period && sample < 5.0 * period)
        b[PERIOD] = period = period + 0.02 * (sample - period);
    b[LAST_SEQ] = seq, b[LAST_AT] = now;
    for (int axis = 0; axis < 3; axis++) {
        double steps = seq_steps(seq, b[ANCHOR_SEQ + axis]);
        elapsed[axis] = isfinite(steps) && steps > 0 ? steps * period : now - b[ANCHOR_AT + axis];
    }
}

static void fold_position(double *b, const double *in, double now, const Settings *s)
{
    int has[3], has_anchor[3];
    for (int axis = 0; axis < 3; axis++)
        has[axis] = isfinite(in[IN_POSITION + axis]), has_anchor[axis] = isfinite(b[ANCHOR_AT + axis]);
    double elapsed[3];
    elapsed_s(b, in, now, elapsed);
    for (int axis = 0; axis < 3; axis++) {
        double new = in[IN_POSITION + axis], e = elapsed[axis];
        int fresh = has[axis] && has_anchor[axis] && new != b[POSITION + axis] && e >= s->min_velocity_dt_s;
        if (fresh) {
            double raw = (new - b[ANCHOR + axis]) / e;
            double alpha = e > s->max_velocity_dt_s ? 1.0 : e / (e + s->velocity_tau_s);
            double velocity = b[VELOCITY + axis];
            b[VELOCITY + axis] = velocity + alpha * (raw - velocity);
        }
        if (fresh || (has[axis] && !has_anchor[axis])) {
            b[ANCHOR + axis] = new, b[ANCHOR_AT + axis] = now, b[ANCHOR_SEQ + axis] = in[IN_SEQ];
        }
        if (has[axis])
            b[POSITION + axis] = new;
    }
}

/* frames.euler_rates_to_body at attitude `ypr`. */
static void euler_rates_to_body(const double ypr[3], const double rates[3], double out[3])
{
    double cp = cos(ypr[1]), sp = sin(ypr[1]), cr = cos(ypr[2]), sr = sin(ypr[2]);
    out[0] = cr * cp * rates[0] + sr * rates[1];
    out[1] = cr * rates[1] - sr * cp * rates[0];
    out[2] = rates[2] + sp * rates[0];
}

/* frames.body_to_euler_rates at attitude `ypr`. */
static void body_to_euler_rates(const double ypr[3], const double body[3], double out[3])
{
    double cp = np_maximum(cos(ypr[1]), 1e-3), sp = sin(ypr[1]), cr = cos(ypr[2]), sr = sin(ypr[2]);
    out[0] = (cr * body[0] - sr * body[1]) / cp;
    out[1] = sr * body[0] + cr * body[1];
    out[2] = body[2] - sp * out[0];
}

static void fold_gyro_bias(double *b, const double *in, double now, const Settings *s)
{
    const double *rotation = in + IN_ROTATION, *previous = b + ROTATION, *gyro = in + IN_GYRO;
    const double *previous_gyro = b + GYRO_RAW;
    double steps = seq_steps(in[IN_SEQ], b[ATTITUDE_SEQ]);
    double elapsed = isfinite(steps) && steps > 0 ? steps * b[PERIOD] : now - b[ATTITUDE_AT];
    if (!(rows_finite3(rotation) && rows_finite3(previous) && rows_finite3(gyro) && rows_finite3(previous_gyro) && elapsed > 1e-3
          && elapsed <= s->max_gyro_dt_s))
        return;
    double delta[3], middle[3], rates[3], implied[3];
    for (int c = 0; c < 3; c++)
        delta[c] = rotation[c] - previous[c];
    delta[0] = np_mod(delta[0] + M_PI, TWO_PI) - M_PI;
    for (int c = 0; c < 3; c++)
        middle[c] = previous[c] + 0.5 * delta[c], rates[c] = delta[c] / elapsed;
    euler_rates_to_body(middle, rates, implied);
    double first_mean = 1.0 / (b[BIAS_SAMPLES] + BIAS_PRIOR + 1.0);
    double alpha = np_maximum(elapsed / (elapsed + s->gyro_bias_tau_s), first_mean);
    b[BIAS_SAMPLES] += 1.0;
    for (int c = 0; c < 3; c++) {
        double bias = b[GYRO_BIAS + c];
        double learned = bias + alpha * (0.5 * (gyro[c] + previous_gyro[c]) - implied[c] - bias);
        b[GYRO_BIAS + c] = bound(learned, -0.2, 0.2);
    }
}

/* FleetEstimator._complementary for a row without R: its attitude into `current`. */
static void complementary(const double *b, const double *in, double now, const Settings *s, int has_gyro,
                          int has_accel, double current[3])
{
    const double *gyro = in + IN_GYRO, *accel = in + IN_ACCEL;
    for (int c = 0; c < 3; c++)
        current[c] = np_nan_to_num(b[ROTATION + c], 0.0, DBL_MAX);
    double last_at = b[ATTITUDE_AT];
    double dt = bound(np_nan_to_num(now - last_at, s->max_gyro_dt_s, DBL_MAX), 0.0, s->max_gyro_dt_s);
    double body[3], rates[3];
    for (int c = 0; c < 3; c++)
        body[c] = has_gyro ? gyro[c] : 0.0;
    body_to_euler_rates(current, body, rates);
    int integrate = has_gyro && isfinite(last_at);
    for (int c = 0; c < 3; c++)
        current[c] = current[c] + (integrate ? rates[c] * dt : 0.0);
    double ax = accel[0], ay = accel[1], az = accel[2], g = s->gravity_m_s2;
    double norm = sqrt(ax * ax + ay * ay + az * az);
    int trusted = has_accel && norm > 0.7 * g && norm < 1.3 * g;
    double weight = trusted ? dt / (dt + s->attitude_tau_s) : 0.0;
    double pitch_error = atan2(ax, hypot(ay, az)) - current[1];
    double roll_error = np_mod(atan2(-az, ay) - current[2] + M_PI, TWO_PI) - M_PI;
    current[1] += np_nan_to_num(weight * pitch_error, 0.0, DBL_MAX);
    current[2] += np_nan_to_num(weight * roll_error, 0.0, DBL_MAX);
}

static void fold_attitude(double *b, const double *in, double now, const Settings *s)
{
    const double *measured = in + IN_ROTATION;
    double rotation[3];
    int has_rotation = rows_finite3(measured), has_gyro = rows_finite3(in + IN_GYRO), has_accel = rows_finite3(in + IN_ACCEL);
    if (has_rotation)
        rotation[0] = measured[0], rotation[1] = measured[1], rotation[2] = measured[2];
    else
        complementary(b, in, now, s, has_gyro, has_accel, rotation);
    rotation[0] = np_wrap_angle(rotation[0]);
    if (has_rotation || has_gyro || has_accel) {
        for (int c = 0; c < 3; c++)
            b[ROTATION + c] = rotation[c];
        b[ATTITUDE_AT] = now, b[ATTITUDE_SEQ] = in[IN_SEQ];
    }
}

static void fold_row(double *b, const double *in, const Settings *s)
{
    double now = in[IN_TIME];
    fold_position(b, in, now, s);
    fold_gyro_bias(b, in, now, s);
    fold_attitude(b, in, now, s);
    for (int c = 0; c < 3; c++) {
        b[GYRO_RAW + c] = in[IN_GYRO + c];
        b[RATES + c] = in[IN_GYRO + c] - b[GYRO_BIAS + c];
    }
    b[READ_AT] = now;
}

/* fold(state, slots, inbound, capacity, n, velocity_tau_s, min_velocity_dt_s, max_velocity_dt_s,
 *      attitude_tau_s, max_gyro_dt_s, gyro_bias_tau_s, gravity_m_s2) */
static PyObject *fold(PyObject *module, PyObject *args)
{
    Py_buffer state, slots, inbound;
    Py_ssize_t capacity, n;
    Settings s;
    if (!PyArg_ParseTuple(args, "w*y*y*nnddddddd", &state, &slots, &inbound, &capacity, &n, &s.velocity_tau_s,
                          &s.min_velocity_dt_s, &s.max_velocity_dt_s, &s.attitude_tau_s, &s.max_gyro_dt_s,
                          &s.gyro_bias_tau_s, &s.gravity_m_s2))
        return NULL;
    PyObject *result = Py_None;
    const Py_ssize_t *rows = slots.buf;
    int fits = capacity >= 0 && n >= 0 && state.len == capacity * WIDTH * (Py_ssize_t)sizeof(double)
        && slots.len == n * (Py_ssize_t)sizeof(Py_ssize_t) && inbound.len == n * IN_WIDTH * (Py_ssize_t)sizeof(double);
    for (Py_ssize_t row = 0; fits && row < n; row++)
        fits = rows[row] >= 0 && rows[row] < capacity;
    if (fits) {
        for (Py_ssize_t row = 0; row < n; row++)
            fold_row((double *)state.buf + rows[row] * WIDTH, (const double *)inbound.buf + row * IN_WIDTH, &s);
        Py_INCREF(result);
    } else {
        PyErr_SetString(PyExc_ValueError, "fold: an array does not fit the capacity and rows");
        result = NULL;
    }
    PyBuffer_Release(&state);
    PyBuffer_Release(&slots);
    PyBuffer_Release(&inbound);
    return result;
}

static PyMethodDef methods[] = {
    {"fold", fold, METH_VARARGS, "Fold one report per slot into the estimator's state, in place."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_fold", NULL, 0, methods};

PyMODINIT_FUNC PyInit__fold(void)
{
    return PyModule_Create(&module_def);
}
