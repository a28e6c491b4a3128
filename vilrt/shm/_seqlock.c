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

/* Where a ring's slots and write count are in its mapping. */
typedef struct {
    Py_ssize_t base, stride, count_off;
    uint64_t depth;
} RingGeometry;

/* What both ends attach with: from args (buffer, base, stride, depth, count_offset) the mapping,
 * held writable in *ring, and its geometry; and the one-record buffer `record` (its bytes go in
 * or out of a slot), held in *rec. Checked against each other; 0 on success, or -1 with an
 * exception set and nothing held. */
static int attach_ring(PyObject *const *args, PyObject *record, int record_flags, Py_buffer *ring, Py_buffer *rec,
                       RingGeometry *g)
{
    g->base = PyLong_AsSsize_t(args[1]);
    g->stride = PyLong_AsSsize_t(args[2]);
    Py_ssize_t depth = PyLong_AsSsize_t(args[3]);
    g->count_off = PyLong_AsSsize_t(args[4]);
    if (PyErr_Occurred())
        return -1;
    if (depth <= 0 || g->stride <= 8 || g->stride % 8 || g->base % 8 || g->count_off % 8 || g->base < 0 ||
        g->count_off < 0) {
        PyErr_SetString(PyExc_ValueError, "bad ring geometry");
        return -1;
    }
    g->depth = (uint64_t)depth;
    if (PyObject_GetBuffer(args[0], ring, PyBUF_WRITABLE) < 0)
        return -1;
    if (PyObject_GetBuffer(record, rec, record_flags) < 0) {
        PyBuffer_Release(ring);
        return -1;
    }
    if (g->base + depth * g->stride > ring->len || g->count_off + 8 > ring->len || rec->len + 8 > g->stride ||
        ((uintptr_t)ring->buf) % 8) {
        PyBuffer_Release(ring);
        PyBuffer_Release(rec);
        PyErr_SetString(PyExc_IndexError, "ring outside buffer");
        return -1;
    }
    return 0;
}

/* Publisher: the single writer's side of a ring; ring.py's RingWriter subclasses it.
 * attach() holds the mapping and the writer's own one-record buffer `rec`; publish(data=None)
 * writes `data` (default: rec; any buffer of at most the slot's record size) as record n into
 * slot n % depth by the seqlock protocol above, then release-stores write count = n + 1, and
 * returns n. detach() releases both buffers (before the mapping is closed). */
typedef struct {
    PyObject_HEAD
    Py_buffer ring;     /* ring.obj is NULL while detached */
    Py_buffer rec;
    RingGeometry g;
    uint64_t next;
} Publisher;

static void publisher_release(Publisher *w)
{
    if (w->ring.obj != NULL)
        PyBuffer_Release(&w->ring);
    if (w->rec.obj != NULL)
        PyBuffer_Release(&w->rec);
}

static void publisher_dealloc(Publisher *w)
{
    publisher_release(w);
    Py_TYPE(w)->tp_free((PyObject *)w);
}

/* attach(buffer, base, stride, depth, count_offset, rec): the writer continues the sequence at
 * the write count it finds (a restarted writer) */
static PyObject *publisher_attach(Publisher *w, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "attach(buffer, base, stride, depth, count_offset, rec)");
        return NULL;
    }
    Py_buffer ring, rec;
    RingGeometry g;
    if (attach_ring(args, args[5], PyBUF_SIMPLE, &ring, &rec, &g) < 0)
        return NULL;
    publisher_release(w);
    w->ring = ring;
    w->rec = rec;
    w->g = g;
    w->next = __atomic_load_n((uint64_t *)((unsigned char *)ring.buf + g.count_off), __ATOMIC_ACQUIRE);
    Py_RETURN_NONE;
}

static PyObject *publisher_detach(Publisher *w, PyObject *unused)
{
    publisher_release(w);
    Py_RETURN_NONE;
}

static PyObject *publisher_publish(Publisher *w, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs > 1) {
        PyErr_SetString(PyExc_TypeError, "publish(data=None)");
        return NULL;
    }
    if (w->ring.obj == NULL) {
        PyErr_SetString(PyExc_ValueError, "the writer is closed");
        return NULL;
    }
    Py_buffer data, *src = &w->rec;
    int own = nargs == 1 && args[0] != Py_None;
    if (own) {
        if (PyObject_GetBuffer(args[0], &data, PyBUF_SIMPLE) < 0)
            return NULL;
        if (data.len + 8 > w->g.stride) {
            PyBuffer_Release(&data);
            PyErr_Format(PyExc_ValueError, "a record of %zd bytes does not fit a slot of %zd", data.len, w->g.stride - 8);
            return NULL;
        }
        src = &data;
    }
    uint64_t n = w->next, seq = 2 * n + 2;
    unsigned char *buf = (unsigned char *)w->ring.buf;
    uint64_t *seqp = (uint64_t *)(buf + w->g.base + (Py_ssize_t)(n % w->g.depth) * w->g.stride);
    __atomic_store_n(seqp, seq - 1, __ATOMIC_RELAXED);
    __atomic_thread_fence(__ATOMIC_RELEASE);
    copy_relaxed_store((unsigned char *)seqp + 8, (const unsigned char *)src->buf, src->len);
    __atomic_store_n(seqp, seq, __ATOMIC_RELEASE);
    w->next = n + 1;
    __atomic_store_n((uint64_t *)(buf + w->g.count_off), n + 1, __ATOMIC_RELEASE);
    if (own)
        PyBuffer_Release(&data);
    return PyLong_FromUnsignedLongLong(n);
}

static PyMethodDef publisher_methods[] = {
    {"attach", (PyCFunction)(void (*)(void))publisher_attach, METH_FASTCALL,
     "attach(buffer, base, stride, depth, count_offset, rec)"},
    {"detach", (PyCFunction)publisher_detach, METH_NOARGS, "Release the mapping and the record buffer."},
    {"publish", (PyCFunction)(void (*)(void))publisher_publish, METH_FASTCALL,
     "Publish data (default: the writer's own rec); returns its record index."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject PublisherType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "vilrt.shm._seqlock.Publisher",
    .tp_basicsize = sizeof(Publisher),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "The single writer's side of a ring (subclassed by ring.RingWriter).",
    .tp_new = PyType_GenericNew,
    .tp_dealloc = (destructor)publisher_dealloc,
    .tp_methods = publisher_methods,
};

/* Cursor: one reader's position on a ring, with its in-order read (next) and its newest read
 * (latest) in C, so that a read is one method call with no argument parsing and no tuple.
 * ring.py's RingReader subclasses it. attach() holds the mapping and the reader's one-record
 * buffer `out` for as long as the cursor is attached; next() and latest() copy into out and
 * return `rec` (a view of out) or None. detach() releases both (before the mapping is closed).
 *
 * next(): acquire-load the write count; when the cursor is behind the oldest intact record, or
 * the record was overwritten while copying, skip ahead to the oldest record still intact and
 * count what was skipped (in `lost` and, atomically, in the ring's shared lost word); copy record
 * `cursor` into out. A slot holding an older sequence than its record (a corrupt segment) raises
 * the `error` type given to attach(). */
typedef struct {
    PyObject_HEAD
    Py_buffer ring;     /* ring.obj is NULL while detached */
    Py_buffer out;
    PyObject *rec, *error, *topic;
    RingGeometry g;
    Py_ssize_t lost_off;
    uint64_t cursor, lost;
    long long last_index;
} Cursor;

static void cursor_release(Cursor *c)
{
    if (c->ring.obj != NULL)
        PyBuffer_Release(&c->ring);
    if (c->out.obj != NULL)
        PyBuffer_Release(&c->out);
    Py_CLEAR(c->rec);
    Py_CLEAR(c->error);
    Py_CLEAR(c->topic);
}

static void cursor_dealloc(Cursor *c)
{
    PyObject_GC_UnTrack(c);
    cursor_release(c);
    Py_TYPE(c)->tp_free((PyObject *)c);
}

static int cursor_traverse(Cursor *c, visitproc visit, void *arg)
{
    Py_VISIT(c->rec);
    Py_VISIT(c->error);
    Py_VISIT(c->topic);
    return 0;
}

static int cursor_clear(Cursor *c)
{
    cursor_release(c);
    return 0;
}

/* attach(buffer, base, stride, depth, count_offset, lost_offset, out, rec, error, topic) */
static PyObject *cursor_attach(Cursor *c, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError,
                        "attach(buffer, base, stride, depth, count_offset, lost_offset, out, rec, error, topic)");
        return NULL;
    }
    Py_ssize_t lost_off = PyLong_AsSsize_t(args[5]);
    if (lost_off == -1 && PyErr_Occurred())
        return NULL;
    Py_buffer ring, out;
    RingGeometry g;
    if (attach_ring(args, args[6], PyBUF_WRITABLE, &ring, &out, &g) < 0)
        return NULL;
    if (lost_off < 0 || lost_off % 8 || lost_off + 8 > ring.len) {
        PyBuffer_Release(&ring);
        PyBuffer_Release(&out);
        PyErr_SetString(PyExc_IndexError, "lost counter outside buffer");
        return NULL;
    }
    cursor_release(c);
    c->ring = ring;
    c->out = out;
    c->rec = Py_NewRef(args[7]);
    c->error = Py_NewRef(args[8]);
    c->topic = Py_NewRef(args[9]);
    c->g = g;
    c->lost_off = lost_off;
    Py_RETURN_NONE;
}

static PyObject *cursor_detach(Cursor *c, PyObject *unused)
{
    cursor_release(c);
    Py_RETURN_NONE;
}

static int cursor_attached(Cursor *c)
{
    if (c->ring.obj != NULL)
        return 1;
    PyErr_SetString(PyExc_ValueError, "the reader is closed");
    return 0;
}

static PyObject *cursor_next(Cursor *c, PyObject *unused)
{
    if (!cursor_attached(c))
        return NULL;
    unsigned char *buf = (unsigned char *)c->ring.buf;
    const uint64_t d = c->g.depth, *countp = (const uint64_t *)(buf + c->g.count_off);
    uint64_t r = c->cursor, skipped = 0;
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
        unsigned char *p = buf + c->g.base + (Py_ssize_t)(r % d) * c->g.stride;
        uint64_t *seqp = (uint64_t *)p, expected = 2 * r + 2;
        uint64_t seen = __atomic_load_n(seqp, __ATOMIC_ACQUIRE);
        if (seen == expected) {
            copy_relaxed_load((unsigned char *)c->out.buf, p + 8, c->out.len);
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
    c->cursor = r;
    if (skipped) {
        c->lost += skipped;
        __atomic_fetch_add((uint64_t *)(buf + c->lost_off), skipped, __ATOMIC_ACQ_REL);
    }
    if (status == 1) {
        c->last_index = (long long)r - 1;
        return Py_NewRef(c->rec);
    }
    if (status < 0)
        return PyErr_Format(c->error, "topic '%S': slot of record %llu holds an older sequence",
                            c->topic, (unsigned long long)r);
    Py_RETURN_NONE;
}

static PyObject *cursor_latest(Cursor *c, PyObject *unused)
{
    if (!cursor_attached(c))
        return NULL;
    unsigned char *buf = (unsigned char *)c->ring.buf;
    const uint64_t *countp = (const uint64_t *)(buf + c->g.count_off);
    for (;;) { /* a retry means the writer lapped the whole ring while we copied */
        uint64_t count = __atomic_load_n(countp, __ATOMIC_ACQUIRE);
        if (count == 0)
            Py_RETURN_NONE;
        uint64_t n = count - 1, expected = 2 * n + 2;
        uint64_t *seqp = (uint64_t *)(buf + c->g.base + (Py_ssize_t)(n % c->g.depth) * c->g.stride);
        if (__atomic_load_n(seqp, __ATOMIC_ACQUIRE) != expected)
            continue;
        copy_relaxed_load((unsigned char *)c->out.buf, (unsigned char *)seqp + 8, c->out.len);
        __atomic_thread_fence(__ATOMIC_ACQUIRE);
        if (__atomic_load_n(seqp, __ATOMIC_RELAXED) == expected) {
            c->last_index = (long long)n;
            return Py_NewRef(c->rec);
        }
    }
}

static PyObject *get_u64(uint64_t v) { return PyLong_FromUnsignedLongLong(v); }

static int set_u64(PyObject *value, uint64_t *field)
{
    if (value == NULL) {
        PyErr_SetString(PyExc_AttributeError, "cannot delete a cursor field");
        return -1;
    }
    PyObject *i = PyNumber_Index(value);
    if (i == NULL)
        return -1;
    unsigned long long v = PyLong_AsUnsignedLongLong(i);
    Py_DECREF(i);
    if (v == (unsigned long long)-1 && PyErr_Occurred())
        return -1;
    *field = v;
    return 0;
}

static PyObject *cursor_get_cursor(Cursor *c, void *x) { return get_u64(c->cursor); }
static int cursor_set_cursor(Cursor *c, PyObject *v, void *x) { return set_u64(v, &c->cursor); }
static PyObject *cursor_get_lost(Cursor *c, void *x) { return get_u64(c->lost); }
static int cursor_set_lost(Cursor *c, PyObject *v, void *x) { return set_u64(v, &c->lost); }
static PyObject *cursor_get_last(Cursor *c, void *x) { return PyLong_FromLongLong(c->last_index); }
static int cursor_set_last(Cursor *c, PyObject *value, void *x)
{
    if (value == NULL) {
        PyErr_SetString(PyExc_AttributeError, "cannot delete a cursor field");
        return -1;
    }
    long long v = PyLong_AsLongLong(value);
    if (v == -1 && PyErr_Occurred())
        return -1;
    c->last_index = v;
    return 0;
}

static PyGetSetDef cursor_getset[] = {
    {"cursor", (getter)cursor_get_cursor, (setter)cursor_set_cursor, "Index of the next record next() returns.", NULL},
    {"lost", (getter)cursor_get_lost, (setter)cursor_set_lost, "Records this reader lost to lapping.", NULL},
    {"last_index", (getter)cursor_get_last, (setter)cursor_set_last, "Index of the record most recently returned (-1: none).", NULL},
    {NULL},
};

static PyMethodDef cursor_methods[] = {
    {"attach", (PyCFunction)(void (*)(void))cursor_attach, METH_FASTCALL,
     "attach(buffer, base, stride, depth, count_offset, lost_offset, out, rec, error, topic)"},
    {"detach", (PyCFunction)cursor_detach, METH_NOARGS, "Release the mapping and the record buffer."},
    {"next", (PyCFunction)cursor_next, METH_NOARGS,
     "The next record in order (rec, refilled), or None when caught up; lapping is skipped and counted."},
    {"latest", (PyCFunction)cursor_latest, METH_NOARGS, "The newest complete record (rec, refilled), or None."},
    {NULL, NULL, 0, NULL},
};

static PyObject *cursor_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    Cursor *c = (Cursor *)type->tp_alloc(type, 0); /* zeroed: detached, cursor 0, lost 0 */
    if (c != NULL)
        c->last_index = -1;
    return (PyObject *)c;
}

static PyTypeObject CursorType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "vilrt.shm._seqlock.Cursor",
    .tp_basicsize = sizeof(Cursor),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "One reader's cursor on a ring (subclassed by ring.RingReader).",
    .tp_new = cursor_new,
    .tp_dealloc = (destructor)cursor_dealloc,
    .tp_traverse = (traverseproc)cursor_traverse,
    .tp_clear = (inquiry)cursor_clear,
    .tp_methods = cursor_methods,
    .tp_getset = cursor_getset,
};

static PyMethodDef methods[] = {
    {"load_u64", (PyCFunction)(void (*)(void))load_u64, METH_FASTCALL, "Acquire-load a u64."},
    {"store_u64", (PyCFunction)(void (*)(void))store_u64, METH_FASTCALL, "Release-store a u64."},
    {"read_batch", (PyCFunction)(void (*)(void))read_batch, METH_FASTCALL,
     "Copy consecutive intact records; returns (copied, observed sequence where it stopped)."},
    {"fetch_add_u64", (PyCFunction)(void (*)(void))fetch_add_u64, METH_FASTCALL,
     "Atomically add to a u64; returns the previous value."},
    {"fetch_or_u64", (PyCFunction)(void (*)(void))fetch_or_u64, METH_FASTCALL,
     "Atomically OR bits into a u64; returns the previous value."},
    {"fetch_and_u64", (PyCFunction)(void (*)(void))fetch_and_u64, METH_FASTCALL,
     "Atomically AND a mask into a u64; returns the previous value."},
    {"read_slot", (PyCFunction)(void (*)(void))read_slot, METH_FASTCALL,
     "Copy one record out of a seqlock slot; returns the observed sequence word."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_seqlock", "Seqlock primitives with C11 acquire/release atomics.",
    -1, methods,
};

PyMODINIT_FUNC PyInit__seqlock(void)
{
    if (PyType_Ready(&CursorType) < 0 || PyType_Ready(&PublisherType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddObjectRef(m, "Cursor", (PyObject *)&CursorType) < 0 ||
        PyModule_AddObjectRef(m, "Publisher", (PyObject *)&PublisherType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
