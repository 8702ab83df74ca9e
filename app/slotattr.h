/* Attribute access by slot, for the compiled modules that walk the server's records
 * (app/engine/_ingest.c, app/view/_gather.c).
 *
 * A class's plain member (a __slots__ entry) under the generic attribute rules (no
 * __getattribute__ or __getattr__ of its own; for writing, no __setattr__ either — a frozen
 * dataclass's — and not read-only) is read and written at its offset, as PyObject_GetAttr and
 * PyObject_SetAttr would reach it through its member descriptor, without their lookups (a third
 * of the report intake's cost). Each name keeps the offsets for the last two classes it was
 * asked of, with each class's version tag: a change to a class or one of its bases changes the
 * tag, and the next access looks again. Anything else goes the generic way, as does reading an
 * unset slot (for its AttributeError). */

#ifndef DUMBDRONE_SLOTATTR_H
#define DUMBDRONE_SLOTATTR_H

#include <Python.h>
#include <structmember.h>

#define SLOT_WAYS 2

typedef struct {
    PyTypeObject *type; /* not a reference: only compared, with its version tag */
    unsigned int version;
    Py_ssize_t offset; /* 0: not a plain member to read: the generic way */
    int settable;      /* and to write */
} SlotWay;

/* One attribute name (an interned string the module holds) and what it has learnt of classes. */
typedef struct {
    PyObject *name;
    SlotWay ways[SLOT_WAYS];
} SlotName;

static const SlotWay *slot_look_up(PyTypeObject *type, SlotName *name)
{
    Py_ssize_t offset = 0;
    int settable = 0;
    if (type->tp_getattro == PyObject_GenericGetAttr) {
        PyObject *descriptor = _PyType_Lookup(type, name->name); /* borrowed; sets no error */
        if (descriptor != NULL && Py_IS_TYPE(descriptor, &PyMemberDescr_Type)) {
            PyMemberDef *member = ((PyMemberDescrObject *)descriptor)->d_member;
            if (member->type == T_OBJECT_EX && member->offset > 0) {
                offset = member->offset;
                settable = !(member->flags & READONLY) && type->tp_setattro == PyObject_GenericSetAttr;
            }
        }
    }
    for (int way = SLOT_WAYS - 1; way > 0; way--) /* the newest first */
        name->ways[way] = name->ways[way - 1];
    name->ways[0] = (SlotWay){type, type->tp_version_tag, offset, settable};
    return &name->ways[0];
}

static inline const SlotWay *slot_way(PyObject *object, SlotName *name)
{
    PyTypeObject *type = Py_TYPE(object);
    for (int way = 0; way < SLOT_WAYS; way++) {
        const SlotWay *kept = &name->ways[way];
        if (kept->type == type && kept->version == type->tp_version_tag && kept->version != 0)
            return kept;
    }
    return slot_look_up(type, name);
}

/* PyObject_GetAttr(object, name->name). */
static inline PyObject *slot_get(PyObject *object, SlotName *name)
{
    Py_ssize_t offset = slot_way(object, name)->offset;
    PyObject *value = offset ? *(PyObject **)((char *)object + offset) : NULL;
    return value != NULL ? Py_NewRef(value) : PyObject_GetAttr(object, name->name);
}

/* PyObject_SetAttr(object, name->name, value), value not NULL. */
static inline int slot_set(PyObject *object, SlotName *name, PyObject *value)
{
    const SlotWay *way = slot_way(object, name);
    if (!way->settable)
        return PyObject_SetAttr(object, name->name, value);
    PyObject **at = (PyObject **)((char *)object + way->offset);
    PyObject *old = *at;
    *at = Py_NewRef(value);
    Py_XDECREF(old);
    return 0;
}

#endif
