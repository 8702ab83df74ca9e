/* Many datagrams to many addresses in one system call, compiled (app/net/batchsend.py).
 *
 * send(fd, datagrams, names, count) does what BatchSender.send does with ctypes and numpy: one
 * struct mmsghdr and one iovec per datagram — the datagram's bytes, its packed sockaddr (`names`
 * holds `count` of them, SOCKADDR_BYTES apart, each as pack_sockaddr writes it: the family in its
 * first two bytes tells its length) — and sendmmsg(2) until all are taken, the kernel takes none
 * or an error other than EINTR stops it. Returns how many the kernel took (the rest are the
 * caller's, as in Python). The GIL is released for the system calls, the bytes held by a copy of
 * the list. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#ifdef __linux__
#include <errno.h>
#include <netinet/in.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

#define SOCKADDR_BYTES 32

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
static int fill(struct mmsghdr *messages, struct iovec *vectors, PyObject *datagrams, char *names,
                Py_ssize_t count)
{
    for (Py_ssize_t i = 0; i < count; i++) {
        PyObject *datagram = PyList_GET_ITEM(datagrams, i);
        if (!PyBytes_Check(datagram)) {
            PyErr_SetString(PyExc_TypeError, "send: every datagram must be bytes");
            return -1;
        }
        char *name = names + i * SOCKADDR_BYTES;
        unsigned short family;
        memcpy(&family, name, sizeof(family));
        vectors[i].iov_base = PyBytes_AS_STRING(datagram);
        vectors[i].iov_len = (size_t)PyBytes_GET_SIZE(datagram);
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
    int fd;
    PyObject *datagrams;
    Py_buffer names;
    Py_ssize_t count;
    if (!PyArg_ParseTuple(args, "iO!y*n", &fd, &PyList_Type, &datagrams, &names, &count))
        return NULL;
    PyObject *result = NULL;
    struct mmsghdr *messages = NULL;
    struct iovec *vectors = NULL;
    if (count < 0 || count > PyList_GET_SIZE(datagrams) || names.len != count * SOCKADDR_BYTES) {
        PyErr_SetString(PyExc_ValueError, "send: the datagrams and addresses do not match the count");
    } else if (count == 0) {
        result = PyLong_FromLong(0);
    } else if ((messages = malloc((size_t)count * sizeof(*messages))) == NULL ||
               (vectors = malloc((size_t)count * sizeof(*vectors))) == NULL) {
        PyErr_NoMemory();
    } else {
        PyObject *held = PyList_GetSlice(datagrams, 0, count); /* the bytes live while the GIL is out */
        if (held != NULL && fill(messages, vectors, held, names.buf, count) == 0)
            result = PyLong_FromSsize_t(send_all(fd, messages, count));
        Py_XDECREF(held);
    }
    free(messages);
    free(vectors);
    PyBuffer_Release(&names);
    return result;
}

static PyMethodDef methods[] = {
    {"send", send_many, METH_VARARGS, "Send datagrams to their addresses with sendmmsg(2)."},
    {NULL, NULL, 0, NULL},
};
#else
static PyMethodDef methods[] = {{NULL, NULL, 0, NULL}};
#endif

static struct PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_sendmany", NULL, 0, methods};

PyMODINIT_FUNC PyInit__sendmany(void)
{
    return PyModule_Create(&module_def);
}
