/* Many datagrams in one system call: Linux's sendmmsg(2) and recvmmsg(2), for the drone endpoint
 * (app/net/batchsend.py and app/net/batchrecv.py).
 *
 * send(fd, datagrams, names, count) -> taken
 *     One struct mmsghdr and one iovec per datagram — the bytes of datagrams[i] (a list of bytes)
 *     to the i-th packed sockaddr of `names` (count of them, SOCKADDR_BYTES apart, as
 *     batchsend.pack_sockaddr writes them: the family in the first two bytes tells the length) —
 *     and sendmmsg(2) until all are taken, the kernel takes none, or an error other than EINTR
 *     stops it. Returns how many the kernel took (the rest are the caller's). The GIL is released
 *     for the system calls; a slice of the list holds the bytes meanwhile.
 *
 * receive(fd, limit, payload, senders, senders_limit) -> (datagrams, addresses)
 *     One recvmmsg(2) call (MSG_DONTWAIT, retried on EINTR) for up to `limit` (1..BATCH)
 *     datagrams into `payload`, the caller's writable buffer of at least limit * READ_BYTES bytes
 *     (a longer datagram is cut at READ_BYTES); returns the bytes of each and its sender as a
 *     (host, port) tuple, or two empty lists when nothing waits; an OSError with its errno for
 *     another error. `senders` is the caller's dict from a sockaddr's bytes (as long as the kernel
 *     wrote it) to its tuple: a known sender costs a lookup, a new one is added, and the dict is
 *     cleared first once it holds `senders_limit` (a flood of senders cannot grow it). The GIL is
 *     held throughout (the call does not wait).
 *
 * Nothing is kept between calls: the buffers and the table are the caller's, the message headers
 * live on the stack (or the heap, for a send) for one call. Only the public C API is used. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

/* batchsend.SOCKADDR_BYTES: room for the larger sockaddr (sockaddr_in6, 28 bytes), aligned. */
#define SOCKADDR_BYTES 32
/* The most datagrams one receive reads, and the bytes kept of each. */
#define BATCH 256
#define READ_BYTES 512

#ifdef __linux__
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

static Py_ssize_t send_all(int fd, struct mmsghdr *messages, Py_ssize_t count)
{
    Py_ssize_t done = 0;
    Py_BEGIN_ALLOW_THREADS
    while (done < count) {
        int sent = sendmmsg(fd, messages + done, (unsigned int)(count - done), 0);
        if (sent < 0 && errno == EINTR)
            continue;
        if (sent <= 0)
            break;
        done += sent;
    }
    Py_END_ALLOW_THREADS
    return done;
}

/* The message headers of `count` datagrams; -1 with an exception set when one is not bytes. */
static int fill_sends(struct mmsghdr *messages, struct iovec *vectors, PyObject *datagrams, char *names,
                      Py_ssize_t count)
{
    for (Py_ssize_t i = 0; i < count; i++) {
        char *bytes;
        Py_ssize_t length;
        PyObject *datagram = PyList_GetItem(datagrams, i);
        if (datagram == NULL || !PyBytes_Check(datagram)) {
            PyErr_SetString(PyExc_TypeError, "send: every datagram must be bytes");
            return -1;
        }
        if (PyBytes_AsStringAndSize(datagram, &bytes, &length) < 0)
            return -1;
        char *name = names + i * SOCKADDR_BYTES;
        unsigned short family;
        memcpy(&family, name, sizeof(family));
        vectors[i].iov_base = bytes;
        vectors[i].iov_len = (size_t)length;
        memset(&messages[i], 0, sizeof(messages[i]));
        messages[i].msg_hdr.msg_name = name;
        messages[i].msg_hdr.msg_namelen = family == AF_INET6 ? sizeof(struct sockaddr_in6) : sizeof(struct sockaddr_in);
        messages[i].msg_hdr.msg_iov = &vectors[i];
        messages[i].msg_hdr.msg_iovlen = 1;
    }
    return 0;
}

/* send(fd, datagrams, names, count) -> taken: see the module's comment. */
static PyObject *send_many(PyObject *module, PyObject *args)
{
    (void)module;
    int fd;
    PyObject *datagrams;
    Py_buffer names;
    Py_ssize_t count;
    if (!PyArg_ParseTuple(args, "iO!y*n", &fd, &PyList_Type, &datagrams, &names, &count))
        return NULL;
    PyObject *result = NULL;
    struct mmsghdr *messages = NULL;
    struct iovec *vectors = NULL;
    if (count < 0 || count > PyList_Size(datagrams) || names.len != count * SOCKADDR_BYTES) {
        PyErr_SetString(PyExc_ValueError, "send: the datagrams and addresses do not match the count");
    } else if (count == 0) {
        result = PyLong_FromLong(0);
    } else if ((messages = malloc((size_t)count * sizeof(*messages))) == NULL
               || (vectors = malloc((size_t)count * sizeof(*vectors))) == NULL) {
        PyErr_NoMemory();
    } else {
        PyObject *held = PyList_GetSlice(datagrams, 0, count); /* the bytes live while the GIL is out */
        if (held != NULL && fill_sends(messages, vectors, held, names.buf, count) == 0)
            result = PyLong_FromSsize_t(send_all(fd, messages, count));
        Py_XDECREF(held);
    }
    free(messages);
    free(vectors);
    PyBuffer_Release(&names);
    return result;
}

/* The (host, port) of a sockaddr_in / sockaddr_in6 (as batchrecv.unpack_sockaddr reads it), or NULL. */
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

/* The sender of one message: from `senders`, else unpacked and added (a new reference, or NULL). */
static PyObject *sender_of(const struct mmsghdr *message, PyObject *senders, Py_ssize_t senders_limit)
{
    socklen_t length = message->msg_hdr.msg_namelen;
    if (length > sizeof(struct sockaddr_in6))
        length = sizeof(struct sockaddr_in6);
    PyObject *key = PyBytes_FromStringAndSize(message->msg_hdr.msg_name, (Py_ssize_t)length);
    if (key == NULL)
        return NULL;
    PyObject *address = PyDict_GetItemWithError(senders, key);
    if (address != NULL) {
        Py_INCREF(address);
    } else if (!PyErr_Occurred() && (address = unpack(message->msg_hdr.msg_name)) != NULL) {
        if (PyDict_Size(senders) >= senders_limit)
            PyDict_Clear(senders);
        if (PyDict_SetItem(senders, key, address) < 0)
            Py_CLEAR(address);
    }
    Py_DECREF(key);
    return address;
}

/* recvmmsg(2) for up to `wanted` datagrams: how many, 0 when none wait, -1 with OSError set. */
static int read_batch(int fd, struct mmsghdr *messages, unsigned int wanted)
{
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
static PyObject *lists_of(const struct mmsghdr *messages, const char *payload, int count, PyObject *senders,
                          Py_ssize_t senders_limit)
{
    PyObject *datagrams = PyList_New(count), *addresses = PyList_New(count);
    if (datagrams == NULL || addresses == NULL)
        goto failed;
    for (int row = 0; row < count; row++) {
        unsigned int length = messages[row].msg_len < READ_BYTES ? messages[row].msg_len : READ_BYTES;
        PyObject *datagram = PyBytes_FromStringAndSize(payload + (size_t)row * READ_BYTES, (Py_ssize_t)length);
        if (datagram == NULL || PyList_SetItem(datagrams, row, datagram) < 0)
            goto failed;
        PyObject *sender = sender_of(&messages[row], senders, senders_limit);
        if (sender == NULL || PyList_SetItem(addresses, row, sender) < 0)
            goto failed;
    }
    return Py_BuildValue("(NN)", datagrams, addresses);
failed:
    Py_XDECREF(datagrams);
    Py_XDECREF(addresses);
    return NULL;
}

/* receive(fd, limit, payload, senders, senders_limit) -> (datagrams, addresses): see the module's comment. */
static PyObject *receive(PyObject *module, PyObject *args)
{
    (void)module;
    int fd;
    Py_ssize_t limit, senders_limit;
    Py_buffer payload;
    PyObject *senders;
    if (!PyArg_ParseTuple(args, "inw*O!n", &fd, &limit, &payload, &PyDict_Type, &senders, &senders_limit))
        return NULL;
    unsigned int wanted = limit < 1 ? 1 : limit > BATCH ? BATCH : (unsigned int)limit;
    PyObject *result = NULL;
    if (payload.len < (Py_ssize_t)wanted * READ_BYTES || senders_limit < 1) {
        PyErr_SetString(PyExc_ValueError, "receive: the payload buffer is too small or the limit not positive");
    } else {
        struct mmsghdr messages[BATCH];
        struct iovec vectors[BATCH];
        struct sockaddr_in6 names[BATCH];
        for (unsigned int row = 0; row < wanted; row++) {
            memset(&messages[row], 0, sizeof(messages[row]));
            vectors[row].iov_base = (char *)payload.buf + (size_t)row * READ_BYTES;
            vectors[row].iov_len = READ_BYTES;
            messages[row].msg_hdr.msg_name = &names[row];
            messages[row].msg_hdr.msg_namelen = sizeof(names[row]);
            messages[row].msg_hdr.msg_iov = &vectors[row];
            messages[row].msg_hdr.msg_iovlen = 1;
        }
        int count = read_batch(fd, messages, wanted);
        if (count >= 0)
            result = lists_of(messages, payload.buf, count, senders, senders_limit);
    }
    PyBuffer_Release(&payload);
    return result;
}

static PyMethodDef methods[] = {
    {"send", send_many, METH_VARARGS, "Send datagrams to their addresses with sendmmsg(2)."},
    {"receive", receive, METH_VARARGS, "Read a batch of datagrams and their senders with recvmmsg(2)."},
    {NULL, NULL, 0, NULL},
};

#else
/* Not Linux: no calls (the endpoint reads and sends one datagram at a time). */
static PyMethodDef methods[] = {{NULL, NULL, 0, NULL}};
#endif

static int define_sizes(PyObject *module)
{
    return PyModule_AddIntConstant(module, "BATCH", BATCH) < 0
                   || PyModule_AddIntConstant(module, "READ_BYTES", READ_BYTES) < 0
                   || PyModule_AddIntConstant(module, "SOCKADDR_BYTES", SOCKADDR_BYTES) < 0
               ? -1
               : 0;
}

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_mmsg", "sendmmsg(2) and recvmmsg(2).", 0,
                                        methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__mmsg(void)
{
    PyObject *module = PyModule_Create(&module_def);
    if (module != NULL && define_sizes(module) < 0)
        Py_CLEAR(module);
    return module;
}
