/*
 * Seqlock primitives for vilrt's shared-memory rings, with C11 atomics.
 *
 * Python cannot issue ordered loads and stores on a shared buffer, and plain stores
 * are only accidentally ordered on x86 (TSO). On weakly ordered CPUs (aarch64
 * vehicle computers) the data of a slot and its sequence word can become visible in
 * any order unless the accesses carry acquire/release semantics. This module makes
 * the ordering explicit, following the seqlock recipe of H.-J. Boehm, "Can seqlocks
 * get along with programming language memory models?" (MSPC 2012):
 *
 *   writer: seq.store(odd, relaxed); fence(release); data stores (relaxed atomics);
 *           seq.store(even, release)
 *   reader: s1 = seq.load(acquire); data loads (relaxed atomics); fence(acquire);
 *           s2 = seq.load(relaxed); the copy is valid iff s1 == s2 == expected (even)
 *
 * Data is copied with relaxed atomic 8-byte (and trailing 1-byte) accesses, so even a
 * racing copy is not undefined behaviour. Guarantees:
 *   - a reader that gets success has a byte-exact copy of one complete record;
 *   - a record is visible to a reader only after all its bytes are (release/acquire);
 *   - store_u64/load_u64 give release/acquire ordering for header counters;
 *   - fetch_add_u64 is an atomic read-modify-write (several readers add to one counter);
 *     fetch_or_u64 / fetch_and_u64 set and clear bits of a shared word (the fault switches).
 * Slots and counters must be 8-byte aligned (the ring layout guarantees it).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

static int get_region(PyObject *obj, Py_ssize_t offset, Py_ssize_t size, int writable,
                      Py_buffer *view, unsigned char **ptr)
{
    if (PyObject_GetBuffer(obj, view, writable ? PyBUF_WRITABLE : PyBUF_SIMPLE) < 0)
        return -1;
    if (offset < 0 || size < 0 || offset + size > view->len) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_IndexError, "region [%zd, %zd) outside buffer of %zd bytes",
                     offset, offset + size, view->len);
        return -1;
    }
    *ptr = (unsigned char *)view->buf + offset;
    if (((uintptr_t)*ptr) % 8 != 0) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_ValueError, "sequence word is not 8-byte aligned");
        return -1;
    }
    return 0;
}

static void copy_relaxed_load(unsigned char *dst, const unsigned char *src, Py_ssize_t n)
{
    Py_ssize_t words = n / 8, i;
    for (i = 0; i < words; i++) {
        uint64_t w = __atomic_load_n((const uint64_t *)(src + 8 * i), __ATOMIC_RELAXED);
        memcpy(dst + 8 * i, &w, 8);
    }
    for (i = words * 8; i < n; i++)
        dst[i] = __atomic_load_n(src + i, __ATOMIC_RELAXED);
}

static void copy_relaxed_store(unsigned char *dst, const unsigned char *src, Py_ssize_t n)
{
    Py_ssize_t words = n / 8, i;
    for (i = 0; i < words; i++) {
        uint64_t w;
        memcpy(&w, src + 8 * i, 8);
        __atomic_store_n((uint64_t *)(dst + 8 * i), w, __ATOMIC_RELAXED);
    }
    for (i = words * 8; i < n; i++)
        __atomic_store_n(dst + i, src[i], __ATOMIC_RELAXED);
}

/* load_u64(buffer, offset) -> int, acquire ordering */
static PyObject *load_u64(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    unsigned char *p;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "load_u64(buffer, offset)");
        return NULL;
    }
    Py_ssize_t off = PyLong_AsSsize_t(args[1]);
    if (off == -1 && PyErr_Occurred())
        return NULL;
    if (get_region(args[0], off, 8, 0, &view, &p) < 0)
        return NULL;
    uint64_t v = __atomic_load_n((uint64_t *)p, __ATOMIC_ACQUIRE);
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLongLong(v);
}

/* store_u64(buffer, offset, value), release ordering */
static PyObject *store_u64(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    unsigned char *p;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "store_u64(buffer, offset, value)");
        return NULL;
    }
    Py_ssize_t off = PyLong_AsSsize_t(args[1]);
    if (off == -1 && PyErr_Occurred())
        return NULL;
    unsigned long long v = PyLong_AsUnsignedLongLong(args[2]);
    if (v == (unsigned long long)-1 && PyErr_Occurred())
        return NULL;
    if (get_region(args[0], off, 8, 1, &view, &p) < 0)
        return NULL;
    __atomic_store_n((uint64_t *)p, (uint64_t)v, __ATOMIC_RELEASE);
    PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

/* fetch_<op>_u64(buffer, offset, operand) -> previous value, acq_rel ordering */
enum fetch_op { FETCH_ADD, FETCH_OR, FETCH_AND };

static PyObject *fetch_u64(PyObject *const *args, Py_ssize_t nargs, enum fetch_op op, const char *usage)
{
    Py_buffer view;
    unsigned char *p;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, usage);
        return NULL;
    }
    Py_ssize_t off = PyLong_AsSsize_t(args[1]);
    if (off == -1 && PyErr_Occurred())
        return NULL;
    unsigned long long d = PyLong_AsUnsignedLongLong(args[2]);
    if (d == (unsigned long long)-1 && PyErr_Occurred())
        return NULL;
    if (get_region(args[0], off, 8, 1, &view, &p) < 0)
        return NULL;
    uint64_t prev;
    switch (op) {
    case FETCH_OR:
        prev = __atomic_fetch_or((uint64_t *)p, (uint64_t)d, __ATOMIC_ACQ_REL);
        break;
    case FETCH_AND:
        prev = __atomic_fetch_and((uint64_t *)p, (uint64_t)d, __ATOMIC_ACQ_REL);
        break;
    default:
        prev = __atomic_fetch_add((uint64_t *)p, (uint64_t)d, __ATOMIC_ACQ_REL);
    }
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLongLong(prev);
}

static PyObject *fetch_add_u64(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return fetch_u64(args, nargs, FETCH_ADD, "fetch_add_u64(buffer, offset, delta)");
}

static PyObject *fetch_or_u64(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return fetch_u64(args, nargs, FETCH_OR, "fetch_or_u64(buffer, offset, bits)");
}

static PyObject *fetch_and_u64(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return fetch_u64(args, nargs, FETCH_AND, "fetch_and_u64(buffer, offset, mask)");
}

/* write_slot(buffer, slot_offset, seq_complete, data): publish one record.
 * The slot is an 8-byte sequence word followed by len(data) bytes. */
static PyObject *write_slot(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view, data;
    unsigned char *p;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "write_slot(buffer, slot_offset, seq_complete, data)");
        return NULL;
    }
    Py_ssize_t off = PyLong_AsSsize_t(args[1]);
    if (off == -1 && PyErr_Occurred())
        return NULL;
    unsigned long long seq = PyLong_AsUnsignedLongLong(args[2]);
    if (seq == (unsigned long long)-1 && PyErr_Occurred())
        return NULL;
    if (seq == 0 || (seq & 1)) {
        PyErr_SetString(PyExc_ValueError, "seq_complete must be even and non-zero");
        return NULL;
    }
    if (PyObject_GetBuffer(args[3], &data, PyBUF_SIMPLE) < 0)
        return NULL;
    if (get_region(args[0], off, 8 + data.len, 1, &view, &p) < 0) {
        PyBuffer_Release(&data);
        return NULL;
    }
    uint64_t *seqp = (uint64_t *)p;
    __atomic_store_n(seqp, (uint64_t)(seq - 1), __ATOMIC_RELAXED);
    __atomic_thread_fence(__ATOMIC_RELEASE);
    copy_relaxed_store(p + 8, (const unsigned char *)data.buf, data.len);
    __atomic_store_n(seqp, (uint64_t)seq, __ATOMIC_RELEASE);
    PyBuffer_Release(&view);
    PyBuffer_Release(&data);
    Py_RETURN_NONE;
}

/* read_slot(buffer, slot_offset, expected_seq, out) -> observed seq.
 * Copies len(out) bytes of the slot's record into out. The copy is valid iff the
 * returned value equals expected_seq; otherwise the slot held another (older: smaller,
 * newer or being rewritten: larger) record and out may hold garbage. */
static PyObject *read_slot(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view, out;
    unsigned char *p;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "read_slot(buffer, slot_offset, expected_seq, out)");
        return NULL;
    }
    Py_ssize_t off = PyLong_AsSsize_t(args[1]);
    if (off == -1 && PyErr_Occurred())
        return NULL;
    unsigned long long expected = PyLong_AsUnsignedLongLong(args[2]);
    if (expected == (unsigned long long)-1 && PyErr_Occurred())
        return NULL;
    if (PyObject_GetBuffer(args[3], &out, PyBUF_WRITABLE) < 0)
        return NULL;
    if (get_region(args[0], off, 8 + out.len, 0, &view, &p) < 0) {
        PyBuffer_Release(&out);
        return NULL;
    }
    uint64_t *seqp = (uint64_t *)p;
    uint64_t s1 = __atomic_load_n(seqp, __ATOMIC_ACQUIRE);
    uint64_t result = s1;
    if (s1 == expected) {
        copy_relaxed_load((unsigned char *)out.buf, p + 8, out.len);
        __atomic_thread_fence(__ATOMIC_ACQUIRE);
        result = __atomic_load_n(seqp, __ATOMIC_RELAXED);
    }
    PyBuffer_Release(&view);
    PyBuffer_Release(&out);
    return PyLong_FromUnsignedLongLong(result);
}

/* read_batch(buffer, first_slot_offset_base, stride, depth, first_index, out) -> (copied, observed)
 * Copies consecutive records first_index, first_index+1, ... (up to len(out) / record size) into
 * out, stopping at the first record that is not (or no longer) intact. Returns how many were
 * copied and the sequence word observed at the record where it stopped (0 if it did not stop). */
static PyObject *read_batch(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view, out;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "read_batch(buffer, base, stride, depth, first_index, record_size, out)");
        return NULL;
    }
    Py_ssize_t base = PyLong_AsSsize_t(args[1]);
    Py_ssize_t stride = PyLong_AsSsize_t(args[2]);
    Py_ssize_t depth = PyLong_AsSsize_t(args[3]);
    unsigned long long first = PyLong_AsUnsignedLongLong(args[4]);
    Py_ssize_t rec = PyLong_AsSsize_t(args[5]);
    if (PyErr_Occurred())
        return NULL;
    if (depth <= 0 || rec <= 0 || stride < rec + 8 || stride % 8 || base % 8) {
        PyErr_SetString(PyExc_ValueError, "bad ring geometry");
        return NULL;
    }
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    if (PyObject_GetBuffer(args[6], &out, PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&view);
        return NULL;
    }
    if (base + depth * stride > view.len || ((uintptr_t)view.buf) % 8) {
        PyBuffer_Release(&view);
        PyBuffer_Release(&out);
        PyErr_SetString(PyExc_IndexError, "ring outside buffer");
        return NULL;
    }
    Py_ssize_t max = out.len / rec, copied = 0;
    uint64_t observed = 0;
    for (; copied < max; copied++) {
        uint64_t n = first + (uint64_t)copied;
        unsigned char *p = (unsigned char *)view.buf + base + (Py_ssize_t)(n % (uint64_t)depth) * stride;
        uint64_t *seqp = (uint64_t *)p, expected = 2 * n + 2;
        uint64_t s1 = __atomic_load_n(seqp, __ATOMIC_ACQUIRE);
        if (s1 != expected) {
            observed = s1;
            break;
        }
        copy_relaxed_load((unsigned char *)out.buf + copied * rec, p + 8, rec);
        __atomic_thread_fence(__ATOMIC_ACQUIRE);
        uint64_t s2 = __atomic_load_n(seqp, __ATOMIC_RELAXED);
        if (s2 != s1) {
            observed = s2;
            break;
        }
    }
    PyBuffer_Release(&view);
    PyBuffer_Release(&out);
    return Py_BuildValue("nK", copied, (unsigned long long)observed);
}

/* read_next(buffer, base, stride, depth, count_offset, cursor, out) -> (status, cursor, skipped)
 * The in-order read of one reader in one call: acquire-load the write count; when the cursor is
 * behind the oldest intact record, or the record was overwritten while copying, skip ahead to the
 * oldest record still intact (counting what was skipped); copy record `cursor` into out.
 * status 1: copied (cursor advanced past it); 0: caught up; -1: a slot holds an older sequence
 * than its record (corrupt segment). */
static PyObject *read_next(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view, out;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "read_next(buffer, base, stride, depth, count_offset, cursor, out)");
        return NULL;
    }
    Py_ssize_t base = PyLong_AsSsize_t(args[1]);
    Py_ssize_t stride = PyLong_AsSsize_t(args[2]);
    Py_ssize_t depth = PyLong_AsSsize_t(args[3]);
    Py_ssize_t count_off = PyLong_AsSsize_t(args[4]);
    unsigned long long cursor = PyLong_AsUnsignedLongLong(args[5]);
    if (PyErr_Occurred())
        return NULL;
    if (depth <= 0 || stride % 8 || base % 8 || count_off % 8) {
        PyErr_SetString(PyExc_ValueError, "bad ring geometry");
        return NULL;
    }
    if (PyObject_GetBuffer(args[0], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    if (PyObject_GetBuffer(args[6], &out, PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&view);
        return NULL;
    }
    if (base + depth * stride > view.len || count_off + 8 > view.len || out.len + 8 > stride ||
        ((uintptr_t)view.buf) % 8) {
        PyBuffer_Release(&view);
        PyBuffer_Release(&out);
        PyErr_SetString(PyExc_IndexError, "ring outside buffer");
        return NULL;
    }
    const uint64_t d = (uint64_t)depth;
    const uint64_t *countp = (const uint64_t *)((unsigned char *)view.buf + count_off);
    uint64_t r = cursor, skipped = 0;
    int status = 0;
    for (;;) {
        uint64_t count = __atomic_load_n(countp, __ATOMIC_ACQUIRE);
        if (r >= count)
            break;
        if (count >= d && r < count - d + 1) { /* the slot of count - depth may be under rewrite */
            skipped += count - d + 1 - r;
            r = count - d + 1;
            continue;
        }
        unsigned char *p = (unsigned char *)view.buf + base + (Py_ssize_t)(r % d) * stride;
        uint64_t *seqp = (uint64_t *)p, expected = 2 * r + 2;
        uint64_t seen = __atomic_load_n(seqp, __ATOMIC_ACQUIRE);
        if (seen == expected) {
            copy_relaxed_load((unsigned char *)out.buf, p + 8, out.len);
            __atomic_thread_fence(__ATOMIC_ACQUIRE);
            seen = __atomic_load_n(seqp, __ATOMIC_RELAXED);
            if (seen == expected) {
                r += 1;
                status = 1;
                break;
            }
        }
        if (seen < expected) {
            status = -1;
            break;
        }
        uint64_t now = __atomic_load_n(countp, __ATOMIC_ACQUIRE); /* lapped while reading: skip */
        uint64_t newer = (now >= d && now - d + 1 > r + 1) ? now - d + 1 : r + 1;
        skipped += newer - r;
        r = newer;
    }
    PyBuffer_Release(&view);
    PyBuffer_Release(&out);
    return Py_BuildValue("iKK", status, (unsigned long long)r, (unsigned long long)skipped);
}

static PyMethodDef methods[] = {
    {"load_u64", (PyCFunction)(void (*)(void))load_u64, METH_FASTCALL, "Acquire-load a u64."},
    {"store_u64", (PyCFunction)(void (*)(void))store_u64, METH_FASTCALL, "Release-store a u64."},
    {"read_next", (PyCFunction)(void (*)(void))read_next, METH_FASTCALL,
     "One in-order read with lapping handled; returns (status, cursor, skipped)."},
    {"read_batch", (PyCFunction)(void (*)(void))read_batch, METH_FASTCALL,
     "Copy consecutive intact records; returns (copied, observed sequence where it stopped)."},
    {"fetch_add_u64", (PyCFunction)(void (*)(void))fetch_add_u64, METH_FASTCALL,
     "Atomically add to a u64; returns the previous value."},
    {"fetch_or_u64", (PyCFunction)(void (*)(void))fetch_or_u64, METH_FASTCALL,
     "Atomically OR bits into a u64; returns the previous value."},
    {"fetch_and_u64", (PyCFunction)(void (*)(void))fetch_and_u64, METH_FASTCALL,
     "Atomically AND a mask into a u64; returns the previous value."},
    {"write_slot", (PyCFunction)(void (*)(void))write_slot, METH_FASTCALL,
     "Publish one record into a seqlock slot."},
    {"read_slot", (PyCFunction)(void (*)(void))read_slot, METH_FASTCALL,
     "Copy one record out of a seqlock slot; returns the observed sequence word."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_seqlock", "Seqlock primitives with C11 acquire/release atomics.",
    -1, methods,
};

PyMODINIT_FUNC PyInit__seqlock(void) { return PyModule_Create(&module); }
