/* The fleet controller's whole cascade in one call, compiled (app/control/fleet.py,
 * FleetController.compute, for a batch whose drones all have their motors on).
 *
 * compute() does drone by drone what the numpy stages do for the whole batch, with the same
 * operations in the same order: the gain schedule's scale from the round-trip delay; the position
 * stage (position P with the velocity as its rate, the speed limit with braking, the velocity PI
 * frozen by the tilt's and the collective's saturation flags, the drag feed-forward; x and z reset
 * and zero for drones that do not hold a position); tilt and collective from the acceleration; the
 * operator's pitch and roll for the drones that do not hold a position; the attitude stage (the
 * gyro, or for drones without one the low-passed derivative of the attitude; the braking limit;
 * Euler rates to body rates); the rate loops, scaled down for drones without a gyro, and the
 * torques; the mixer with its desaturation and thrust curve; and the saturation flags the next
 * call's anti-windup reads. The PID loops are pidcore.h's, as the compiled bank update's.
 *
 * So it gives numpy's doubles, but for libm's sin, cos, atan2 and hypot where numpy's own differ
 * and for the mixer's two-term sums of products, which numpy leaves to BLAS (that may fuse them):
 * an ulp or so. It updates the state of each drone in place as it goes, so a batch that names a
 * slot twice is declined (False, nothing touched) and left to numpy, which reads every old state
 * first; a slot out of range is an error.
 *
 * Arrays, one tuple of them in this order (C-contiguous; float64 unless said; `cap` slots, `n`
 * rows, `m` motors):
 *   banks        four times params (cap, 3, 8), state (cap, 3, 9) updated, periods (3,): the
 *                position, velocity, attitude and rate banks
 *   fleet        max_speed (cap,), position_braking (cap, 2), attitude_braking (cap, 3), the
 *                derivative's last attitude (cap, 3), held time (cap,) and rates (cap, 3) updated,
 *                max_tilt, tan_max_tilt, knee, min_scale (cap,), mix_saturation (cap, 4) int8 and
 *                accel_saturation (cap, 3) int8 updated, mixing (m, 4), inertia (3,)
 *   batch        slots (n,) intp, position, velocity, rotation, rates, target (n, 3), yaw, pitch,
 *                roll (n,), hold (n,) bool, dt (n,)
 *   out          motors (n, m), saturated (n,) bool, terms (12, 5, n): error, p, i, d, output of
 *                the loops x, z, altitude, yaw, pitch, roll, vx, vz, vy, yaw_rate, pitch_rate,
 *                roll_rate (the attitude loops' output after the braking limit)
 * then the delay (n,) or None (no gain schedule); the banks' uses (uses_i, uses_d, filters each,
 * in the banks' order); cap, n, m; and the constants: drag per kg, the derivative's tau, mass,
 * gravity, max collective, max thrust per motor, thrust curve k, the rate loops' scale without a
 * gyro. (One tuple of arrays, not nested tuples of "y*": PyArg_ParseTuple sizes its clean-up list
 * by the top-level arguments, and nested buffers overrun it.) */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "cascade.h"
#include "mixcore.h"
#include "slots.h"

/* FleetController.gain_scale: 1 up to the knee, then knee / delay, within [min_scale, 1]. */
static double gain_scale(const Fleet *f, Py_ssize_t slot, double delay)
{
    double knee = f->knee[slot], scale = delay > knee ? knee / delay : 1.0;
    return bound(isnan(scale) ? 1.0 : scale, f->min_scale[slot], 1.0);
}

/* PositionStage._limit_speed: the velocity setpoint from the position loops' error and output. */
static void limit_speed(const Fleet *f, Py_ssize_t slot, double pos[3][STATES], double speed_sp[3])
{
    const double *braking = f->position_braking + slot * 2;
    double distance = hypot(pos[X][ERROR], pos[Z][ERROR]);
    double allowed = np_minimum(f->max_speed[slot], sqrt(2.0 * braking[0] * distance));
    double speed = hypot(pos[X][OUTPUT], pos[Z][OUTPUT]);
    double scale = speed > allowed ? allowed / np_maximum(speed, 1e-12) : 1.0;
    double vertical = sqrt(2.0 * braking[1] * fabs(pos[Y][ERROR]));
    speed_sp[X] = pos[X][OUTPUT] * scale;
    speed_sp[Y] = bound(pos[Y][OUTPUT], -vertical, vertical);
    speed_sp[Z] = pos[Z][OUTPUT] * scale;
}

/* PositionStage.update for one drone: the acceleration setpoint (world axes) and both banks' terms. */
static void position_stage(const Fleet *f, const Batch *b, const Row *r, double accel[3])
{
    const double *position = b->position + r->row * 3, *velocity = b->velocity + r->row * 3;
    int hold = b->hold[r->row];
    double pos[3][STATES], speed_sp[3];
    for (int axis = X; axis <= Z; axis++) {
        Py_ssize_t at = r->slot * 3 + axis;
        if (!hold && axis != Y) {
            reset_loop(&f->position, at, pos[axis]);
            continue;
        }
        Loop loop = {.measurement = position[axis], .setpoint = b->target[r->row * 3 + axis], .dt = r->dt,
                     .scale = r->scale, .has_rate = 1, .rate = velocity[axis]};
        bank_step(&f->position, &loop, at, pos[axis]);
    }
    limit_speed(f, r->slot, pos, speed_sp);
    const signed char *tilt_saturation = f->accel_saturation + r->slot * 3;
    int saturation[3] = {tilt_saturation[X], f->mix_saturation[r->slot * 4 + THRUST], tilt_saturation[Z]};
    for (int axis = X; axis <= Z; axis++) {
        Py_ssize_t at = r->slot * 3 + axis;
        double vel[STATES];
        if (!hold && axis != Y) {
            reset_loop(&f->velocity, at, vel);
            accel[axis] = 0.0;
        } else {
            Loop loop = {.measurement = velocity[axis], .setpoint = speed_sp[axis], .dt = r->dt,
                         .scale = r->scale, .saturation = saturation[axis]};
            bank_step(&f->velocity, &loop, at, vel);
            accel[axis] = f->drag_per_kg * speed_sp[axis];
            accel[axis] += vel[OUTPUT];
        }
        put_terms(b, r, POSITION_LOOPS + WORLD_LOOP[axis], pos[axis], pos[axis][OUTPUT]);
        put_terms(b, r, VELOCITY_LOOPS + WORLD_LOOP[axis], vel, vel[OUTPUT]);
    }
}

typedef struct {
    double pitch, roll, thrust;
    signed char saturation[3];
} Tilt;

/* position.tilt_and_thrust for one drone, from its measured attitude's cosines and sines. */
static Tilt tilt_and_thrust(const Fleet *f, const Row *r, const double accel[3])
{
    Tilt t;
    double g = f->gravity;
    double up = np_maximum(g + accel[Y], 0.1 * g);
    double horizontal = hypot(accel[X], accel[Z]);
    double allowed = up * f->tan_max_tilt[r->slot];
    int limited = horizontal > allowed;
    double scale = limited ? allowed / np_maximum(horizontal, 1e-12) : 1.0;
    double ax = accel[X] * scale, az = accel[Z] * scale;
    double forward = ax * r->cy + az * -r->sy;
    double right = ax * r->sy + az * r->cy;
    t.pitch = atan2(-forward, up);
    t.roll = atan2(right, hypot(forward, up));
    double tilt_cos = r->cp * r->cr;
    tilt_cos = np_maximum(isnan(tilt_cos) ? 1.0 : tilt_cos, MIN_TILT_COS);
    t.thrust = bound(f->mass * (g + accel[Y]) / tilt_cos, 0.0, f->max_collective);
    t.saturation[X] = limited ? sign_flag(accel[X]) : 0;
    t.saturation[Y] = 0;
    t.saturation[Z] = limited ? sign_flag(accel[Z]) : 0;
    return t;
}

/* frames.euler_rates_to_body. */
static void euler_to_body(const Row *r, const double euler[3], double body[3])
{
    body[0] = r->cr * r->cp * euler[0] + r->sr * euler[1];
    body[1] = r->cr * euler[1] - r->sr * r->cp * euler[0];
    body[2] = euler[2] + r->sp * euler[0];
}

/* frames.body_to_euler_rates (pitch kept off ±90°). */
static void body_to_euler(const Row *r, const double body[3], double euler[3])
{
    double cp = np_maximum(r->cp, 1e-3);
    euler[0] = (r->cr * body[0] - r->sr * body[1]) / cp;
    euler[1] = r->sr * body[0] + r->cr * body[1];
    euler[2] = body[2] - r->sp * euler[0];
}

/* AttitudeDerivative.update for one drone: its attitude's low-passed rates of change. */
static void attitude_derivative(const Fleet *f, const Row *r, double rate[3])
{
    double *last = f->last + r->slot * 3, *stored = f->derived + r->slot * 3;
    const double *attitude = r->rotation;
    double dt = isfinite(r->dt) && r->dt > 0 ? r->dt : 0.0, held = f->held[r->slot] + dt;
    int valid = rows_finite3(attitude), seen = rows_finite3(last);
    int differ = attitude[0] != last[0] || attitude[1] != last[1] || attitude[2] != last[2];
    int changed = valid && seen && differ && held > 0;
    double alpha = dt / (dt + f->tau);
    for (int axis = 0; axis < 3; axis++) {
        double delta = attitude[axis] - last[axis];
        if (axis == 0)
            delta = np_mod(delta + M_PI, 2.0 * M_PI) - M_PI;
        double target = changed ? delta / held : stored[axis];
        rate[axis] = stored[axis] + alpha * (target - stored[axis]);
        stored[axis] = rate[axis];
    }
    f->held[r->slot] = changed || !seen ? 0.0 : held;
    if (valid && (changed || !seen))
        for (int axis = 0; axis < 3; axis++)
            last[axis] = attitude[axis];
}

/* AttitudeStage.update for one drone: body-rate setpoint and measured body rates (gyro order). */
static void attitude_stage(const Fleet *f, const Batch *b, const Row *r, const double setpoint[3], int has_gyro,
                           double rate_sp[3], double measured[3])
{
    const double *gyro = b->rates + r->row * 3;
    if (has_gyro) {
        for (int axis = 0; axis < 3; axis++)
            measured[axis] = gyro[axis];
    } else {
        double derived[3], body[3];
        attitude_derivative(f, r, derived);
        euler_to_body(r, derived, body);
        for (int axis = 0; axis < 3; axis++)
            measured[axis] = isnan(body[axis]) ? 0.0 : body[axis];
    }
    int uses_d = f->attitude.uses.uses_d;
    double euler[3] = {0.0, 0.0, 0.0}, limited[3];
    if (uses_d)
        body_to_euler(r, measured, euler);
    for (int axis = 0; axis < 3; axis++) {
        Py_ssize_t at = r->slot * 3 + axis;
        Loop loop = {.measurement = r->rotation[axis], .setpoint = setpoint[axis], .dt = r->dt,
                     .scale = r->scale, .has_rate = uses_d, .rate = euler[axis]};
        double values[STATES];
        bank_step(&f->attitude, &loop, at, values);
        double braking = fabs(values[ERROR]);
        braking *= 2.0 * f->attitude_braking[at];
        braking = sqrt(braking);
        limited[axis] = bound(values[OUTPUT], -braking, braking);
        put_terms(b, r, ATTITUDE_LOOPS + axis, values, limited[axis]);
    }
    euler_to_body(r, limited, rate_sp);
}

/* RateStage.update for one drone: torques about (y, z, x), frozen by the mixer's flags. */
static void rate_stage(const Fleet *f, const Batch *b, const Row *r, const double measured[3],
                       const double rate_sp[3], int has_gyro, double torque[3])
{
    double scale = has_gyro ? r->scale : r->scale * f->no_gyro_scale;
    for (int axis = 0; axis < 3; axis++) {
        Loop loop = {.measurement = measured[axis], .setpoint = rate_sp[axis], .dt = r->dt, .scale = scale,
                     .saturation = f->mix_saturation[r->slot * 4 + 1 + axis]};
        double values[STATES];
        bank_step(&f->rate, &loop, r->slot * 3 + axis, values);
        torque[axis] = values[OUTPUT] * f->inertia[axis];
        put_terms(b, r, RATE_LOOPS + axis, values, values[OUTPUT]);
    }
}

/* FleetController.compute for one drone. */
static void control_row(const Fleet *f, const Batch *b, Py_ssize_t row)
{
    Py_ssize_t slot = b->slots[row];
    const double *rotation = b->rotation + row * 3;
    Row r = {row, slot, b->dt[row], b->delay != NULL ? gain_scale(f, slot, b->delay[row]) : 1.0,
             cos(rotation[0]), sin(rotation[0]), cos(rotation[1]), sin(rotation[1]), cos(rotation[2]),
             sin(rotation[2]), rotation};
    double accel[3], setpoint[3], rate_sp[3], measured[3], torque[3];
    position_stage(f, b, &r, accel);
    Tilt tilt = tilt_and_thrust(f, &r, accel);
    int hold = b->hold[row], has_gyro = rows_finite3(b->rates + row * 3);
    double max_tilt = f->max_tilt[slot];
    setpoint[0] = b->yaw[row];
    setpoint[1] = hold ? tilt.pitch : bound(b->pitch[row], -max_tilt, max_tilt);
    setpoint[2] = hold ? tilt.roll : bound(b->roll[row], -max_tilt, max_tilt);
    attitude_stage(f, b, &r, setpoint, has_gyro, rate_sp, measured);
    rate_stage(f, b, &r, measured, rate_sp, has_gyro, torque);
    double wrench[4] = {tilt.thrust, torque[0], torque[1], torque[2]};
    for (int axis = 0; axis < 4; axis++)
        wrench[axis] = isnan(wrench[axis]) ? 0.0 : wrench[axis];
    signed char *mix_saturation = f->mix_saturation + slot * 4, *accel_saturation = f->accel_saturation + slot * 3;
    b->saturated[row] = (unsigned char)mix(f, wrench, b->motors + row * f->motors, mix_saturation);
    for (int axis = X; axis <= Z; axis++)
        accel_saturation[axis] = hold ? tilt.saturation[axis] : 0;
}

/* Buffers, in the order of the arguments. */
enum {
    B_POSITION_BANK, B_VELOCITY_BANK = 3, B_ATTITUDE_BANK = 6, B_RATE_BANK = 9,
    B_MAX_SPEED = 12, B_POSITION_BRAKING, B_ATTITUDE_BRAKING, B_LAST, B_HELD, B_DERIVED, B_MAX_TILT,
    B_TAN_MAX_TILT, B_KNEE, B_MIN_SCALE, B_MIX_SATURATION, B_ACCEL_SATURATION, B_MIXING, B_INERTIA,
    B_SLOTS, B_POSITION, B_VELOCITY, B_ROTATION, B_RATES, B_TARGET, B_YAW, B_PITCH, B_ROLL, B_HOLD, B_DT,
    B_MOTORS, B_SATURATED, B_TERMS, B_DELAY, BUFFERS
};

/* Whether every buffer has the size the capacity, rows and motors call for. */
static int buffers_fit(const Py_buffer *b, Py_ssize_t cap, Py_ssize_t n, Py_ssize_t m)
{
    Py_ssize_t f = (Py_ssize_t)sizeof(double);
    Py_ssize_t bytes[BUFFERS] = {
        [B_MAX_SPEED] = cap * f, [B_POSITION_BRAKING] = 2 * cap * f, [B_ATTITUDE_BRAKING] = 3 * cap * f,
        [B_LAST] = 3 * cap * f, [B_HELD] = cap * f, [B_DERIVED] = 3 * cap * f, [B_MAX_TILT] = cap * f,
        [B_TAN_MAX_TILT] = cap * f, [B_KNEE] = cap * f, [B_MIN_SCALE] = cap * f, [B_MIX_SATURATION] = 4 * cap,
        [B_ACCEL_SATURATION] = 3 * cap, [B_MIXING] = 4 * m * f, [B_INERTIA] = 3 * f,
        [B_SLOTS] = n * (Py_ssize_t)sizeof(Py_ssize_t), [B_POSITION] = 3 * n * f, [B_VELOCITY] = 3 * n * f,
        [B_ROTATION] = 3 * n * f, [B_RATES] = 3 * n * f, [B_TARGET] = 3 * n * f, [B_YAW] = n * f,
        [B_PITCH] = n * f, [B_ROLL] = n * f, [B_HOLD] = n, [B_DT] = n * f, [B_MOTORS] = n * m * f,
        [B_SATURATED] = n, [B_TERMS] = LOOPS * TERMS * n * f, [B_DELAY] = n * f,
    };
    for (int bank = B_POSITION_BANK; bank <= B_RATE_BANK; bank += 3) {
        bytes[bank] = PARAMS * 3 * cap * f;
        bytes[bank + 1] = STATES * 3 * cap * f;
        bytes[bank + 2] = 3 * f;
    }
    for (int i = 0; i < BUFFERS; i++)
        if (b[i].obj != NULL && b[i].len != bytes[i])
            return 0;
    return 1;
}

static Bank bank_of(const Py_buffer *b, int first, const int *uses)
{
    Bank bank = {b[first].buf, b[first + 2].buf, b[first + 1].buf, {uses[0], uses[1], uses[2]}};
    return bank;
}

static void fill(Fleet *f, Batch *batch, const Py_buffer *b, const int uses[12], Py_ssize_t n)
{
    f->position = bank_of(b, B_POSITION_BANK, uses);
    f->velocity = bank_of(b, B_VELOCITY_BANK, uses + 3);
    f->attitude = bank_of(b, B_ATTITUDE_BANK, uses + 6);
    f->rate = bank_of(b, B_RATE_BANK, uses + 9);
    f->max_speed = b[B_MAX_SPEED].buf, f->position_braking = b[B_POSITION_BRAKING].buf;
    f->attitude_braking = b[B_ATTITUDE_BRAKING].buf, f->last = b[B_LAST].buf, f->held = b[B_HELD].buf;
    f->derived = b[B_DERIVED].buf, f->max_tilt = b[B_MAX_TILT].buf, f->tan_max_tilt = b[B_TAN_MAX_TILT].buf;
    f->knee = b[B_KNEE].buf, f->min_scale = b[B_MIN_SCALE].buf, f->mix_saturation = b[B_MIX_SATURATION].buf;
    f->accel_saturation = b[B_ACCEL_SATURATION].buf, f->mixing = b[B_MIXING].buf, f->inertia = b[B_INERTIA].buf;
    batch->slots = b[B_SLOTS].buf, batch->position = b[B_POSITION].buf, batch->velocity = b[B_VELOCITY].buf;
    batch->rotation = b[B_ROTATION].buf, batch->rates = b[B_RATES].buf, batch->target = b[B_TARGET].buf;
    batch->yaw = b[B_YAW].buf, batch->pitch = b[B_PITCH].buf, batch->roll = b[B_ROLL].buf;
    batch->hold = b[B_HOLD].buf, batch->dt = b[B_DT].buf, batch->delay = b[B_DELAY].buf;
    batch->motors = b[B_MOTORS].buf, batch->saturated = b[B_SATURATED].buf, batch->terms = b[B_TERMS].buf;
    batch->n = n;
}

/* The buffers of `arrays` (every one but the delay's, in the enum's order) and of `delay` unless it
 * is None, writable where the kernel writes; 0 on success, -1 with an exception set. */
static int get_buffers(PyObject *arrays, PyObject *delay, Py_buffer *b)
{
    static const int written[] = {B_POSITION_BANK + 1, B_VELOCITY_BANK + 1, B_ATTITUDE_BANK + 1, B_RATE_BANK + 1,
                                  B_LAST, B_HELD, B_DERIVED, B_MIX_SATURATION, B_ACCEL_SATURATION, B_MOTORS,
                                  B_SATURATED, B_TERMS};
    if (PyTuple_GET_SIZE(arrays) != B_DELAY) {
        PyErr_SetString(PyExc_ValueError, "compute: wrong number of arrays");
        return -1;
    }
    for (int i = 0; i < B_DELAY; i++) {
        int flags = PyBUF_C_CONTIGUOUS;
        for (size_t k = 0; k < sizeof(written) / sizeof(written[0]); k++)
            flags |= written[k] == i ? PyBUF_WRITABLE : 0;
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(arrays, i), &b[i], flags) < 0)
            return -1;
    }
    return delay == Py_None ? 0 : PyObject_GetBuffer(delay, &b[B_DELAY], PyBUF_C_CONTIGUOUS);
}

/* compute(arrays, delay, uses, cap, n, m, constants): see the module's comment; `uses` are the
 * four banks' (uses_i, uses_d, filters), one after the other. True when done, False when declined
 * (a slot given twice). */
static PyObject *compute(PyObject *module, PyObject *args)
{
    Py_buffer b[BUFFERS];
    int uses[12];
    Fleet f;
    Batch batch;
    PyObject *arrays, *delay, *result = NULL;
    Py_ssize_t cap, n;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "O!O(pppppppppppp)nnn(dddddddd)", &PyTuple_Type, &arrays, &delay, &uses[0],
                          &uses[1], &uses[2], &uses[3], &uses[4], &uses[5], &uses[6], &uses[7], &uses[8], &uses[9],
                          &uses[10], &uses[11], &cap, &n, &f.motors, &f.drag_per_kg, &f.tau, &f.mass, &f.gravity,
                          &f.max_collective, &f.max_thrust, &f.curve_k, &f.no_gyro_scale))
        return NULL;
    if (get_buffers(arrays, delay, b) < 0)
        goto done;
    if (cap < 0 || n < 0 || f.motors < 1 || f.motors > MAX_MOTORS || !buffers_fit(b, cap, n, f.motors)) {
        PyErr_SetString(PyExc_ValueError, "compute: an array does not fit the capacity, rows and motors");
        goto done;
    }
    int distinct = distinct_slots(b[B_SLOTS].buf, n, cap, "compute");
    if (distinct < 0)
        goto done;
    if (distinct) {
        fill(&f, &batch, b, uses, n);
        for (Py_ssize_t row = 0; row < n; row++)
            control_row(&f, &batch, row);
    }
    result = PyBool_FromLong(distinct);
done:
    for (int i = 0; i < BUFFERS; i++)
        if (b[i].obj != NULL)
            PyBuffer_Release(&b[i]);
    return result;
}

static PyMethodDef methods[] = {
    {"compute", compute, METH_VARARGS, "The fleet controller's cascade for a batch of drones, in place."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_cascade", NULL, 0, methods};

PyMODINIT_FUNC PyInit__cascade(void)
{
    return PyModule_Create(&module_def);
}
