/* Many datagrams from one socket in one system call, compiled (app/net/batchrecv.py).
 *
 * receive(fd, limit) does what BatchReceiver.receive does with ctypes: one recvmmsg(2) call
 * (MSG_DONTWAIT, retried on EINTR) into BATCH buffers of READ_BYTES, and returns (datagrams,
 * senders) — the bytes of each and its sender as an (host, port) tuple, as unpack_sockaddr gives
 * it — or two empty lists when nothing waits; an OSError (with its errno) for another error.
 *
 * Each sender's address tuple is made once and kept in a table keyed by the sockaddr's bytes (the
 * kernel's length of them), so a datagram from a known sender costs a lookup, not a string and a
 * tuple; past ADDRESS_CACHE_LIMIT senders the table starts again (a flood of senders cannot grow
 * it). The buffers and the table are the module's: it is called with the GIL held throughout. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#ifdef __linux__
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>

/* batchrecv.BATCH, READ_BYTES and ADDRESS_CACHE_LIMIT (the tests hold them equal). */
#define BATCH 256
#define READ_BYTES 512
#define ADDRESS_CACHE_LIMIT 65536
#define KEY_BYTES 28 /* sizeof(struct sockaddr_in6), the larger */
#define TABLE_SIZE (2 * ADDRESS_CACHE_LIMIT) /* a power of two, at most half full */

typedef struct {
    unsigned char key[KEY_BYTES];
    PyObject *address; /* NULL: the entry is free */
} Entry;

static char payload[BATCH][READ_BYTES];
static struct sockaddr_in6 names[BATCH];
static struct iovec vectors[BATCH];
static struct mmsghdr messages[BATCH];
static Entry table[TABLE_SIZE];
static Py_ssize_t entries;

static void forget_addresses(void)
{
    for (Py_ssize_t at = 0; at < TABLE_SIZE; at++)
        Py_CLEAR(table[at].address);
    entries = 0;
}

/* The (host, port) of a sockaddr_in / sockaddr_in6 (as unpack_sockaddr reads it), or NULL. */
static PyObject *unpack(const unsigned char *raw)
{
    char host[INET6_ADDRSTRLEN];
    sa_family_t family;
    memcpy(&family, raw, sizeof(family));
    const void *where = family == AF_INET6 ? (const void *)(raw + 8) : (const void *)(raw + 4);
    if (inet_ntop(family == AF_INET6 ? AF_INET6 : AF_INET, where, host, sizeof(host)) == NULL)
        return PyErr_SetFromErrno(PyExc_OSError);
    unsigned port = ((unsigned)raw[2] << 8) | raw[3];
    return Py_BuildValue("(sI)", host, port);
}

static uint64_t hash_key(const unsigned char *key)
{
    uint64_t hash = 1469598103934665603ULL;
    for (int at = 0; at < KEY_BYTES; at++)
        hash = (hash ^ key[at]) * 1099511628211ULL;
    return hash;
}

/* The sender of one message: from the table, else unpacked and kept (a new reference, or NULL). */
static PyObject *sender_of(const struct mmsghdr *message)
{
    unsigned char key[KEY_BYTES] = {0};
    socklen_t length = message->msg_hdr.msg_namelen;
    memcpy(key, message->msg_hdr.msg_name, length < KEY_BYTES ? length : KEY_BYTES);
    size_t at = (size_t)hash_key(key) & (TABLE_SIZE - 1);
    while (table[at].address != NULL) {
        if (memcmp(table[at].key, key, KEY_BYTES) == 0) {
            Py_INCREF(table[at].address);
            return table[at].address;
        }
        at = (at + 1) & (TABLE_SIZE - 1);
    }
    PyObject *address = unpack(key);
    if (address == NULL)
        return NULL;
    if (entries >= ADDRESS_CACHE_LIMIT) {
        forget_addresses();
        at = (size_t)hash_key(key) & (TABLE_SIZE - 1);
    }
    memcpy(table[at].key, key, KEY_BYTES);
    Py_INCREF(address);
    table[at].address = address;
    entries++;
    return address;
}

/* recvmmsg(2) for up to `wanted` datagrams: how many, 0 when none wait, -1 with OSError set. */
static int read_batch(int fd, unsigned int wanted)
{
    for (unsigned int row = 0; row < wanted; row++) {
        memset(&messages[row], 0, sizeof(messages[row]));
        vectors[row].iov_base = payload[row];
        vectors[row].iov_len = READ_BYTES;
        messages[row].msg_hdr.msg_name = &names[row];
        messages[row].msg_hdr.msg_namelen = sizeof(names[row]);
        messages[row].msg_hdr.msg_iov = &vectors[row];
        messages[row].msg_hdr.msg_iovlen = 1;
    }
    for (;;) {
        int count = recvmmsg(fd, messages, wanted, MSG_DONTWAIT, NULL);
        if (count >= 0)
            return count;
        if (errno == EINTR)
            continue;
        if (errno == EAGAIN || errno == EWOULDBLOCK)
            return 0;
        PyErr_SetFromErrno(PyExc_OSError);
        return -1;
    }
}

/* The lists of `count` received messages, or NULL. */
static PyObject *lists_of(int count)
{
    PyObject *datagrams = PyList_New(count), *senders = PyList_New(count);
    if (datagrams == NULL || senders == NULL)
        goto failed;
    for (int row = 0; row < count; row++) {
        unsigned int length = messages[row].msg_len < READ_BYTES ? messages[row].msg_len : READ_BYTES;
        PyObject *datagram = PyBytes_FromStringAndSize(payload[row], (Py_ssize_t)length);
        PyObject *sender = datagram == NULL ? NULL : sender_of(&messages[row]);
        if (sender == NULL) {
            Py_XDECREF(datagram);
            goto failed;
        }
        PyList_SET_ITEM(datagrams, row, datagram);
        PyList_SET_ITEM(senders, row, sender);
    }
    return Py_BuildValue("(NN)", datagrams, senders);
failed:
    Py_XDECREF(datagrams);
    Py_XDECREF(senders);
    return NULL;
}

/* receive(fd, limit) -> (datagrams, senders): see the module's comment. */
static PyObject *receive(PyObject *module, PyObject *args)
{
    int fd;
    Py_ssize_t limit;
    if (!PyArg_ParseTuple(args, "in", &fd, &limit))
        return NULL;
    unsigned int wanted = limit < 1 ? 1 : limit > BATCH ? BATCH : (unsigned int)limit;
    int count = read_batch(fd, wanted);
    return count < 0 ? NULL : lists_of(count);
}

static PyMethodDef methods[] = {
    {"receive", receive, METH_VARARGS, "Read a batch of datagrams and their senders with recvmmsg(2)."},
    {NULL, NULL, 0, NULL},
};

static int define_limits(PyObject *module)
{
    return PyModule_AddIntConstant(module, "BATCH", BATCH) < 0
                   || PyModule_AddIntConstant(module, "READ_BYTES", READ_BYTES) < 0
                   || PyModule_AddIntConstant(module, "ADDRESS_CACHE_LIMIT", ADDRESS_CACHE_LIMIT) < 0
               ? -1
               : 0;
}
#else
static PyMethodDef methods[] = {{NULL, NULL, 0, NULL}};

static int define_limits(PyObject *module)
{
    (void)module;
    return 0;
}
#endif

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_recvmany", NULL, 0, methods};

PyMODINIT_FUNC PyInit__recvmany(void)
{
    PyObject *module = PyModule_Create(&module_def);
    if (module != NULL && define_limits(module) < 0)
        Py_CLEAR(module);
    return module;
}
