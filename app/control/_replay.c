/* The latency predictor's replay of the commands in flight, compiled (app/control/predictor.py).
 *
 * replay() is Predictor._simulate's loop over the window's commands, drone by drone instead of
 * command by command: per drone the same operations in the same order on the same doubles, so it
 * gives numpy's results to the last bit or so (only libm's exp, sin and cos may differ from
 * numpy's by an ulp). Every array is C-contiguous float64; the state arrays are updated in place:
 *
 *   position, velocity, rotation, rates  (3, n)   yaw/pitch/roll order for rotation and rates
 *   applied                              (4, n)   the lagged wrench (thrust, yaw, pitch, roll)
 *   wrench                               (ages, 4, n), newest command first
 *   lead_decay, inside                   (ages, n)
 *   pieces                               (ages,) int64: integration steps of each command, 0: none
 *   leads                                (ages,) uint8: whether the command moves the lag first
 *   model   (tau, 1/I_yaw, 1/I_pitch, 1/I_roll, mass, drag per kg, gravity) */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

typedef struct {
    double tau, inverse_inertia[3], mass, drag_per_kg, gravity;
} Model;

/* One drone's replayed state (component order as in the arrays). */
typedef struct {
    double position[3], velocity[3], rotation[3], rates[3], applied[4];
} Flight;

/* Predictor._advance for one drone: one step of dt under a constant command. */
static void advance(Flight *f, const double command[4], double dt, const Model *m)
{
    double tau = m->tau, decay = 1.0 - exp(dt * (-1.0 / tau));
    double tau_decay = tau * decay, tau_dt = tau * dt, half_dt = 0.5 * dt, half_dt2 = 0.5 * dt * dt;
    double gap[4], lag_area[4], once[4], body[3], turn[3], middle[3];
    for (int c = 0; c < 4; c++) {
        gap[c] = command[c] - f->applied[c];
        lag_area[c] = gap[c] * tau_decay;
        once[c] = command[c] * dt - lag_area[c];
    }
    for (int c = 0; c < 3; c++) {
        double twice = half_dt2 * command[c + 1] - gap[c + 1] * tau_dt;
        twice += lag_area[c + 1] * tau;
        body[c] = f->rates[c] * dt;
        body[c] += twice * m->inverse_inertia[c];
    }
    for (int c = 0; c < 4; c++)
        f->applied[c] += gap[c] * decay;
    double cp = fmax(cos(f->rotation[1]), 1e-3), sp = sin(f->rotation[1]);
    double cr = cos(f->rotation[2]), sr = sin(f->rotation[2]);
    turn[0] = cr * body[0];
    turn[0] -= sr * body[1];
    turn[0] /= cp;
    turn[1] = sr * body[0];
    turn[1] += cr * body[1];
    turn[2] = body[2] - sp * turn[0];
    for (int c = 0; c < 3; c++) {
        middle[c] = 0.5 * turn[c];
        middle[c] += f->rotation[c];
        f->rotation[c] += turn[c];
        f->rates[c] += once[c + 1] * m->inverse_inertia[c];
    }
    double cy = cos(middle[0]), sy = sin(middle[0]), cpm = cos(middle[1]), spm = sin(middle[1]);
    double crm = cos(middle[2]), srm = sin(middle[2]);
    double accel[3];
    accel[0] = sy * srm - cy * spm * crm;
    accel[1] = cpm * crm;
    accel[2] = sy * spm * crm;
    accel[2] += cy * srm;
    double lift = once[0] / (m->mass * fmax(dt, 1e-9)), drag_divisor = 1.0 + m->drag_per_kg * dt;
    for (int c = 0; c < 3; c++)
        accel[c] *= lift;
    accel[1] -= m->gravity;
    for (int c = 0; c < 3; c++) {
        double previous = f->velocity[c], velocity = accel[c] * dt;
        velocity += previous;
        velocity /= drag_divisor;
        f->position[c] += (previous + velocity) * half_dt;
        f->velocity[c] = velocity;
    }
}

typedef struct {
    Py_buffer position, velocity, rotation, rates, applied, wrench, lead_decay, inside, pieces, leads;
} Buffers;

#define BUFFER_COUNT 10

static Py_buffer *buffer_at(Buffers *b, int index)
{
    Py_buffer *all[BUFFER_COUNT] = {&b->position, &b->velocity, &b->rotation, &b->rates, &b->applied,
                                    &b->wrench, &b->lead_decay, &b->inside, &b->pieces, &b->leads};
    return all[index];
}

static void release(Buffers *b, int count)
{
    for (int i = 0; i < count; i++)
        PyBuffer_Release(buffer_at(b, i));
}

/* Whether every buffer holds what n drones and `ages` commands need. */
static int sizes_fit(Buffers *b, Py_ssize_t n, Py_ssize_t ages)
{
    Py_ssize_t doubles = (Py_ssize_t)sizeof(double);
    return b->position.len == 3 * n * doubles && b->velocity.len == 3 * n * doubles
        && b->rotation.len == 3 * n * doubles && b->rates.len == 3 * n * doubles
        && b->applied.len == 4 * n * doubles && b->wrench.len == ages * 4 * n * doubles
        && b->lead_decay.len == ages * n * doubles && b->inside.len == ages * n * doubles
        && b->pieces.len == ages * (Py_ssize_t)sizeof(long long) && b->leads.len == ages;
}

static void replay_drone(Buffers *b, Py_ssize_t j, Py_ssize_t n, Py_ssize_t ages, const Model *m)
{
    double *state[4] = {b->position.buf, b->velocity.buf, b->rotation.buf, b->rates.buf};
    double *applied = b->applied.buf, *wrench = b->wrench.buf;
    const double *lead_decay = b->lead_decay.buf, *inside = b->inside.buf;
    const long long *pieces = b->pieces.buf;
    const unsigned char *leads = b->leads.buf;
    Flight f;
    for (int c = 0; c < 3; c++) {
        f.position[c] = state[0][c * n + j], f.velocity[c] = state[1][c * n + j];
        f.rotation[c] = state[2][c * n + j], f.rates[c] = state[3][c * n + j];
    }
    for (int c = 0; c < 4; c++)
        f.applied[c] = applied[c * n + j];
    for (Py_ssize_t age = ages - 1; age >= 0; age--) {
        double command[4];
        for (int c = 0; c < 4; c++)
            command[c] = wrench[(age * 4 + c) * n + j];
        if (leads[age])
            for (int c = 0; c < 4; c++)
                f.applied[c] += (command[c] - f.applied[c]) * lead_decay[age * n + j];
        double dt = pieces[age] > 0 ? inside[age * n + j] / (double)pieces[age] : 0.0;
        if (!(dt > 0.0))
            continue; /* a step of no time leaves a finite state as it is */
        for (long long piece = 0; piece < pieces[age]; piece++)
            advance(&f, command, dt, m);
    }
    for (int c = 0; c < 3; c++) {
        state[0][c * n + j] = f.position[c], state[1][c * n + j] = f.velocity[c];
        state[2][c * n + j] = f.rotation[c], state[3][c * n + j] = f.rates[c];
    }
    for (int c = 0; c < 4; c++)
        applied[c * n + j] = f.applied[c];
}

/* replay(position, velocity, rotation, rates, applied, wrench, lead_decay, inside, pieces, leads,
 *        n, ages, tau, inverse_inertia_yaw, _pitch, _roll, mass, drag_per_kg, gravity) */
static PyObject *replay(PyObject *module, PyObject *args)
{
    Buffers b;
    Py_ssize_t n, ages;
    Model m;
    if (!PyArg_ParseTuple(args, "w*w*w*w*w*y*y*y*y*y*nnddddddd", &b.position, &b.velocity, &b.rotation,
                          &b.rates, &b.applied, &b.wrench, &b.lead_decay, &b.inside, &b.pieces, &b.leads,
                          &n, &ages, &m.tau, &m.inverse_inertia[0], &m.inverse_inertia[1],
                          &m.inverse_inertia[2], &m.mass, &m.drag_per_kg, &m.gravity))
        return NULL;
    if (n < 0 || ages < 0 || !sizes_fit(&b, n, ages)) {
        release(&b, BUFFER_COUNT);
        PyErr_SetString(PyExc_ValueError, "replay: an array does not fit the drone and command counts");
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t j = 0; j < n; j++)
        replay_drone(&b, j, n, ages, &m);
    Py_END_ALLOW_THREADS
    release(&b, BUFFER_COUNT);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"replay", replay, METH_VARARGS, "Replay a window of commands through the nominal model, in place."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_replay", NULL, 0, methods};

PyMODINIT_FUNC PyInit__replay(void)
{
    return PyModule_Create(&module_def);
}
