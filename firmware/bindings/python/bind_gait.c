/* bind_gait.c - nervo._nvcore wrappers of the gait image (firmware/core/nv_gait.h) and the batch
 * of controllers the simulator steps.
 *
 * CtrlBatch holds N controllers loaded from N gait images by nv_gait_load, each with its own
 * copy of the image bytes (nv_ctrl_t's programs point into them). tick() steps all N in one C
 * loop with the GIL released; the batch refuses a second tick from another thread meanwhile.
 * Arrays travel through the buffer protocol; outputs are numpy arrays made through numpy's
 * Python API (no numpy C API, so no build-time numpy dependency).
 *
 * tick(nthread > 1) runs on a worker pool owned by the batch: nthread - 1 pthreads, started at
 * the first such tick and joined in the batch's dealloc (or when a later tick asks for another
 * nthread). Starting threads on every tick cost tens of microseconds a step, more than a small
 * batch's whole tick. Between ticks the workers sleep on a condition variable: they do not spin,
 * because the physics (mujoco.batch's own threads) runs between two ticks on the same cores.
 * The calling thread works too. Controllers are handed out in small chunks from an atomic
 * counter, so a batch whose fallen (inactive) controllers sit in one half still splits evenly.
 * Every controller is ticked by exactly one thread and depends on nothing else, so the result
 * is bit-exact whatever nthread (tests/firmware/test_ctrl_binding.py).
 */
#include "nvcore_bind.h"

#include <pthread.h>
#include <stdatomic.h>
#include <string.h>
#include <unistd.h>

#include "nv_ctrl.h"
#include "nv_gait.h"

/* ValueError(message) with attributes set from a NULL-terminated list of (name, value) pairs;
 * the values are stolen references. */
static PyObject *raise_with_attrs(PyObject *message, const char *n1, PyObject *v1, const char *n2,
                                  PyObject *v2, const char *n3, PyObject *v3)
{
    PyObject *exc = NULL;
    if (message != NULL && v1 != NULL && v2 != NULL && v3 != NULL) {
        exc = PyObject_CallFunctionObjArgs(PyExc_ValueError, message, NULL);
        if (exc != NULL && PyObject_SetAttrString(exc, n1, v1) == 0 &&
            PyObject_SetAttrString(exc, n2, v2) == 0 && PyObject_SetAttrString(exc, n3, v3) == 0)
            PyErr_SetObject(PyExc_ValueError, exc);
    }
    Py_XDECREF(exc);
    Py_XDECREF(message);
    Py_XDECREF(v1);
    Py_XDECREF(v2);
    Py_XDECREF(v3);
    return NULL;
}

/* numpy.zeros((rows, cols), dtype=int32) and a writable view of it. */
static PyObject *new_int32_matrix(Py_ssize_t rows, Py_ssize_t cols, Py_buffer *view)
{
    PyObject *np = PyImport_ImportModule("numpy");
    if (np == NULL) return NULL;
    PyObject *out = PyObject_CallMethod(np, "zeros", "((nn)s)", rows, cols, "int32");
    Py_DECREF(np);
    if (out == NULL) return NULL;
    if (nv_bind_int32_buffer(out, view, 1, "output") < 0) {
        Py_DECREF(out);
        return NULL;
    }
    return out;
}

/* expect_body: None, a (body_name, servo_ids, n_terminals) tuple, or any object with those
 * attributes (a GaitImage, a body manifest). Returns 0 and *has = 0 for None. */
static int parse_body(PyObject *obj, nv_body_sig_t *sig, int *has)
{
    *has = 0;
    if (obj == NULL || obj == Py_None) return 0;
    PyObject *name, *ids, *nt;
    if (PyTuple_Check(obj)) {
        if (PyTuple_GET_SIZE(obj) != 3) {
            PyErr_SetString(PyExc_TypeError,
                            "expect_body tuple must be (body_name, servo_ids, n_terminals)");
            return -1;
        }
        name = PyTuple_GET_ITEM(obj, 0);
        ids = PyTuple_GET_ITEM(obj, 1);
        nt = PyTuple_GET_ITEM(obj, 2);
        Py_INCREF(name);
        Py_INCREF(ids);
        Py_INCREF(nt);
    } else {
        name = PyObject_GetAttrString(obj, "body_name");
        ids = PyObject_GetAttrString(obj, "servo_ids");
        nt = PyObject_GetAttrString(obj, "n_terminals");
        if (name == NULL || ids == NULL || nt == NULL) {
            Py_XDECREF(name);
            Py_XDECREF(ids);
            Py_XDECREF(nt);
            PyErr_SetString(PyExc_TypeError, "expect_body needs body_name, servo_ids and "
                                             "n_terminals (or a tuple of the three, or None)");
            return -1;
        }
    }
    int rc = -1;
    PyObject *seq = NULL;
    Py_ssize_t name_len;
    const char *utf8 = PyUnicode_AsUTF8AndSize(name, &name_len);
    if (utf8 == NULL) goto done;
    memset(sig, 0, sizeof *sig);
    sig->name_hash = nv_gait_body_hash((const uint8_t *)utf8, (size_t)name_len);
    seq = PySequence_Fast(ids, "servo_ids must be a sequence of ints");
    if (seq == NULL) goto done;
    Py_ssize_t nj = PySequence_Fast_GET_SIZE(seq);
    if (nj > (Py_ssize_t)NV_MAX_JOINTS) {
        PyErr_Format(PyExc_ValueError, "expect_body has %zd joints, at most %u", nj, NV_MAX_JOINTS);
        goto done;
    }
    sig->n_joints = (uint8_t)nj;
    for (Py_ssize_t j = 0; j < nj; j++) {
        long id = PyLong_AsLong(PySequence_Fast_GET_ITEM(seq, j));
        if (id == -1 && PyErr_Occurred()) goto done;
        if (id < 0 || id > 255) {
            PyErr_Format(PyExc_ValueError, "expect_body servo ID %ld out of 0..255", id);
            goto done;
        }
        sig->servo_id[j] = (uint8_t)id;
    }
    long n_terms = PyLong_AsLong(nt);
    if (n_terms == -1 && PyErr_Occurred()) goto done;
    if (n_terms < 0 || n_terms > 255) {
        PyErr_Format(PyExc_ValueError, "expect_body n_terminals %ld out of 0..255", n_terms);
        goto done;
    }
    sig->n_terminals = (uint8_t)n_terms;
    *has = 1;
    rc = 0;
done:
    Py_XDECREF(seq);
    Py_DECREF(name);
    Py_DECREF(ids);
    Py_DECREF(nt);
    return rc;
}

/* ---- gait_verify ---------------------------------------------------------------------- */
static PyObject *py_gait_verify(PyObject *self, PyObject *args, PyObject *kw)
{
    (void)self;
    static char *kwlist[] = {"image", "expect_body", NULL};
    Py_buffer img;
    PyObject *body = Py_None;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "y*|O", kwlist, &img, &body)) return NULL;
    nv_body_sig_t sig;
    int has = 0;
    if (parse_body(body, &sig, &has) < 0) {
        PyBuffer_Release(&img);
        return NULL;
    }
    nv_ctrl_t *ctrl = PyMem_Malloc(sizeof *ctrl);
    if (ctrl == NULL) {
        PyBuffer_Release(&img);
        return PyErr_NoMemory();
    }
    nv_gait_detail_t detail;
    nv_gait_err_t err = nv_gait_load_ex(img.buf, (size_t)img.len, has ? &sig : NULL, ctrl, &detail,
                                        NULL);
    PyMem_Free(ctrl);
    PyBuffer_Release(&img);
    char text[256];
    nv_gait_describe(err, &detail, text, sizeof text);
    return Py_BuildValue("(is)", (int)err, err == NV_GAIT_OK ? "ok" : text);
}

static PyObject *q16_list(const q16_t *v, Py_ssize_t n)
{
    PyObject *l = PyList_New(n);
    if (l == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *x = PyLong_FromLong((long)v[i]);
        if (x == NULL) { Py_DECREF(l); return NULL; }
        PyList_SET_ITEM(l, i, x);
    }
    return l;
}

/* gait_decode(image) -> dict of what nv_gait_decode read, reals as Q16 ints. */
static PyObject *py_gait_decode(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer img;
    if (!PyArg_ParseTuple(args, "y*", &img)) return NULL;
    nv_gait_decoded_t *g = PyMem_Malloc(sizeof *g);
    if (g == NULL) {
        PyBuffer_Release(&img);
        return PyErr_NoMemory();
    }
    nv_gait_detail_t detail;
    nv_gait_err_t err = nv_gait_decode(img.buf, (size_t)img.len, g, &detail);
    PyObject *d = NULL;
    if (err != NV_GAIT_OK) {
        char text[256];
        nv_gait_describe(err, &detail, text, sizeof text);
        raise_with_attrs(PyUnicode_FromString(text), "code", PyLong_FromLong((long)err), "text",
                         PyUnicode_FromString(text), "index", PyLong_FromLong(-1));
        goto done;
    }
    const Py_ssize_t nj = g->body.n_joints, n = g->params.n_neurons;
    q16_t lo[NV_MAX_JOINTS], hi[NV_MAX_JOINTS], gain[NV_MAX_JOINTS];
    for (Py_ssize_t j = 0; j < nj; j++) {
        lo[j] = g->joint[j].lo_rad;
        hi[j] = g->joint[j].hi_rad;
        gain[j] = g->joint[j].gain;
    }
    PyObject *ids = PyBytes_FromStringAndSize((const char *)g->body.servo_id, nj);
    PyObject *w = PyList_New(n);
    PyObject *progs = PyList_New(n);
    if (w != NULL && progs != NULL)
        for (Py_ssize_t i = 0; i < n; i++) {
            PyList_SET_ITEM(w, i, q16_list(g->params.w[i], n));
            PyList_SET_ITEM(progs, i, PyBytes_FromStringAndSize(
                                          (const char *)g->program[i].code, g->program[i].len));
        }
    d = Py_BuildValue("{s:N,s:k,s:N,s:i,s:k,s:N,s:N,s:N,s:l,s:l,s:N,s:N,s:N,s:N,s:N}",
                      "body_name", PyUnicode_DecodeUTF8((const char *)g->name, g->name_bytes, "replace"),
                      "name_hash", (unsigned long)g->body.name_hash,
                      "servo_ids", ids,
                      "n_terminals", (int)g->body.n_terminals,
                      "step_us", (unsigned long)g->params.step_us,
                      "tau_s", q16_list(g->params.tau_s, n),
                      "T_s", q16_list(g->params.T_s, n),
                      "w", w,
                      "b", (long)g->params.b,
                      "u0", (long)g->params.u0,
                      "joint_lo_rad", q16_list(lo, nj),
                      "joint_hi_rad", q16_list(hi, nj),
                      "joint_gain", q16_list(gain, nj),
                      "consts", q16_list(g->consts, NV_VM_N_CONSTS),
                      "programs", progs);
done:
    PyMem_Free(g);
    PyBuffer_Release(&img);
    return d;
}

static PyObject *py_gait_strerror(PyObject *self, PyObject *args)
{
    (void)self;
    int err;
    if (!PyArg_ParseTuple(args, "i", &err)) return NULL;
    return PyUnicode_FromString(nv_gait_strerror((nv_gait_err_t)err));
}

/* ---- CtrlBatch ------------------------------------------------------------------------ */
#define NV_BATCH_MAX_THREADS 64

/* One tick's work: controllers [0, n), handed out chunk by chunk through `next`. Inactive
 * controllers (a fallen simulation, say) keep their state; their row gets the targets of that
 * unchanged state. */
typedef struct {
    nv_ctrl_t *ctrl;
    const q16_t *terminals;
    q16_t *targets;
    const uint8_t *active;  /* NULL: all */
    Py_ssize_t n, nt, nj, chunk;
    atomic_size_t next;     /* first controller not yet handed out */
} tick_job_t;

static void tick_work(tick_job_t *job)
{
    for (;;) {
        const size_t begin = atomic_fetch_add_explicit(&job->next, (size_t)job->chunk,
                                                       memory_order_relaxed);
        if (begin >= (size_t)job->n) return;
        const Py_ssize_t end = (Py_ssize_t)begin + job->chunk < job->n
                                   ? (Py_ssize_t)begin + job->chunk : job->n;
        for (Py_ssize_t k = (Py_ssize_t)begin; k < end; k++) {
            nv_ctrl_t *c = &job->ctrl[k];
            q16_t *y = job->targets + k * job->nj;
            if (job->active == NULL || job->active[k]) {
                nv_ctrl_tick(c, job->terminals + k * job->nt, y);
            } else {
                for (uint8_t j = 0; j < c->n_joints; j++)
                    y[j] = nv_joint_target_rad(&c->joint[j], nv_ctrl_unit_output(c, (uint8_t)j));
            }
        }
    }
}

/* The workers of one batch. `generation` counts the ticks handed to the pool. A worker that
 * wakes for a new generation joins the tick only while it is open: the caller closes it when
 * every chunk has been taken, and then waits only for the workers that joined. One that the
 * scheduler wakes later (on a loaded machine that can take milliseconds) skips that tick
 * instead of holding it up. */
typedef struct {
    pthread_mutex_t lock;
    pthread_cond_t start;   /* generation changed, or stop */
    pthread_cond_t finish;  /* the tick is closed and the last worker in it left */
    unsigned long generation;
    int n_workers;          /* threads started (nthread - 1, fewer if pthread_create failed) */
    int open;               /* workers may still join this generation's tick */
    int in_tick;            /* workers that joined it and are still ticking */
    int stop;
    pid_t pid;              /* the process that started the threads (see pool_of) */
    tick_job_t *job;
    pthread_t thread[NV_BATCH_MAX_THREADS];
} tick_pool_t;

static void *pool_worker(void *arg)
{
    tick_pool_t *p = arg;
    unsigned long seen = 0;
    pthread_mutex_lock(&p->lock);
    for (;;) {
        while (!p->stop && p->generation == seen) pthread_cond_wait(&p->start, &p->lock);
        if (p->stop) break;
        seen = p->generation;
        if (!p->open) continue;   /* too late: the caller has taken every chunk already */
        p->in_tick++;
        tick_job_t *job = p->job;
        pthread_mutex_unlock(&p->lock);
        tick_work(job);
        pthread_mutex_lock(&p->lock);
        if (--p->in_tick == 0 && !p->open) pthread_cond_signal(&p->finish);
    }
    pthread_mutex_unlock(&p->lock);
    return NULL;
}

/* Stop and join the workers, free the pool. In a forked child the threads do not exist (fork
 * copies only the calling thread), so there is nothing to join or destroy: the copy of the
 * pool is dropped as it is. */
static void pool_free(tick_pool_t *p)
{
    if (p == NULL) return;
    if (p->pid != getpid()) {
        PyMem_RawFree(p);
        return;
    }
    pthread_mutex_lock(&p->lock);
    p->stop = 1;
    pthread_cond_broadcast(&p->start);
    pthread_mutex_unlock(&p->lock);
    for (int t = 0; t < p->n_workers; t++) pthread_join(p->thread[t], NULL);
    pthread_cond_destroy(&p->finish);
    pthread_cond_destroy(&p->start);
    pthread_mutex_destroy(&p->lock);
    PyMem_RawFree(p);
}

/* A pool of up to n_workers threads, or NULL (out of memory, or no thread could start: the
 * caller then ticks everything itself). Called with the GIL held. */
static tick_pool_t *pool_new(int n_workers)
{
    tick_pool_t *p = PyMem_RawCalloc(1, sizeof *p);
    if (p == NULL) return NULL;
    if (pthread_mutex_init(&p->lock, NULL) != 0) {
        PyMem_RawFree(p);
        return NULL;
    }
    if (pthread_cond_init(&p->start, NULL) != 0) {
        pthread_mutex_destroy(&p->lock);
        PyMem_RawFree(p);
        return NULL;
    }
    if (pthread_cond_init(&p->finish, NULL) != 0) {
        pthread_cond_destroy(&p->start);
        pthread_mutex_destroy(&p->lock);
        PyMem_RawFree(p);
        return NULL;
    }
    p->pid = getpid();
    for (int t = 0; t < n_workers; t++) {
        if (pthread_create(&p->thread[t], NULL, pool_worker, p) != 0) break;
        p->n_workers = t + 1;   /* under no lock: no job is handed out before pool_new returns */
    }
    if (p->n_workers == 0) {
        pool_free(p);
        return NULL;
    }
    return p;
}

/* Run job on the pool and on the calling thread; returns when every controller is ticked:
 * this thread's tick_work returns once every chunk is taken, and the chunks other threads took
 * are done when the workers that joined have left. No worker touches job after that. */
static void pool_run(tick_pool_t *p, tick_job_t *job)
{
    pthread_mutex_lock(&p->lock);
    p->job = job;
    p->open = 1;
    p->generation++;
    pthread_cond_broadcast(&p->start);
    pthread_mutex_unlock(&p->lock);
    tick_work(job);
    pthread_mutex_lock(&p->lock);
    p->open = 0;
    while (p->in_tick > 0) pthread_cond_wait(&p->finish, &p->lock);
    pthread_mutex_unlock(&p->lock);
}

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    uint8_t n_joints, n_neurons, n_terminals;
    int busy;               /* a tick is running with the GIL released */
    nv_ctrl_t *ctrl;        /* n controllers */
    uint8_t **image;        /* n private copies of the images; the programs point into them */
    tick_pool_t *pool;      /* NULL until a tick with nthread > 1 */
    int pool_nthread;       /* the nthread the pool was made for */
} ctrl_batch_t;

static void batch_dealloc(ctrl_batch_t *b)
{
    pool_free(b->pool);
    if (b->image != NULL)
        for (Py_ssize_t k = 0; k < b->n; k++) PyMem_Free(b->image[k]);
    PyMem_Free(b->image);
    PyMem_Free(b->ctrl);
    Py_TYPE(b)->tp_free((PyObject *)b);
}

/* The batch's pool for nthread (> 1), made or remade as needed; NULL means tick on this
 * thread alone. A pool inherited through fork() has no threads in this process: replace it. */
static tick_pool_t *pool_of(ctrl_batch_t *b, int nthread)
{
    if (b->pool != NULL && (b->pool_nthread != nthread || b->pool->pid != getpid())) {
        tick_pool_t *old = b->pool;
        b->pool = NULL;
        Py_BEGIN_ALLOW_THREADS
        pool_free(old);
        Py_END_ALLOW_THREADS
    }
    if (b->pool == NULL) {
        b->pool = pool_new(nthread - 1);
        b->pool_nthread = nthread;
    }
    return b->pool;
}

static int batch_enter(ctrl_batch_t *b)
{
    if (b->busy) {
        PyErr_SetString(PyExc_RuntimeError, "CtrlBatch is ticking in another thread; use one "
                                            "batch per thread");
        return -1;
    }
    return 0;
}

static PyObject *batch_tick(ctrl_batch_t *b, PyObject *args, PyObject *kwargs)
{
    static char *kwlist[] = {"terminals", "active", "nthread", NULL};
    PyObject *arg = NULL, *active_obj = Py_None;
    int nthread = 1;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "O|Oi", kwlist, &arg, &active_obj, &nthread))
        return NULL;
    if (nthread < 1 || nthread > NV_BATCH_MAX_THREADS) {
        PyErr_Format(PyExc_ValueError, "nthread must be 1..%d, got %d", NV_BATCH_MAX_THREADS, nthread);
        return NULL;
    }
    if (batch_enter(b) < 0) return NULL;
    Py_buffer in, out, act = {0};
    if (nv_bind_int32_buffer(arg, &in, 0, "terminals") < 0) return NULL;
    if (in.ndim != 2 || in.shape[0] != b->n || in.shape[1] != b->n_terminals) {
        if (in.ndim != 2)
            PyErr_Format(PyExc_ValueError, "terminals must have shape (%zd, %u) (batch size, "
                         "n_terminals), got a %d-D array", b->n, (unsigned)b->n_terminals, in.ndim);
        else
            PyErr_Format(PyExc_ValueError, "terminals must have shape (%zd, %u) (batch size, "
                         "n_terminals), got (%zd, %zd)", b->n, (unsigned)b->n_terminals,
                         in.shape[0], in.shape[1]);
        PyBuffer_Release(&in);
        return NULL;
    }
    const uint8_t *active = NULL;
    if (active_obj != Py_None) {
        if (PyObject_GetBuffer(active_obj, &act, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
            PyBuffer_Release(&in);
            return NULL;
        }
        if (act.itemsize != 1 || act.ndim != 1 || act.shape[0] != b->n) {
            PyErr_Format(PyExc_ValueError, "active must be a bool or uint8 array of shape (%zd,)",
                         b->n);
            PyBuffer_Release(&act);
            PyBuffer_Release(&in);
            return NULL;
        }
        active = act.buf;
    }
    PyObject *res = new_int32_matrix(b->n, b->n_joints, &out);
    if (res == NULL) {
        if (active != NULL) PyBuffer_Release(&act);
        PyBuffer_Release(&in);
        return NULL;
    }
    /* a few active controllers take less time than waking a worker (microseconds each) */
    Py_ssize_t n_active = b->n;
    if (active != NULL) {
        n_active = 0;
        for (Py_ssize_t k = 0; k < b->n; k++) n_active += active[k] != 0;
    }
    if (nthread > b->n) nthread = (int)b->n;
    b->busy = 1;   /* from here: pool_of may release the GIL */
    tick_pool_t *pool = nthread > 1 && n_active >= 4 ? pool_of(b, nthread) : NULL;
    /* chunks of a few controllers: small enough to even out inactive and costly ones, large
     * enough that the shared counter is touched rarely (16 chunks per thread) */
    Py_ssize_t chunk = pool != NULL ? b->n / (16 * (Py_ssize_t)nthread) : b->n;
    tick_job_t job = {b->ctrl, in.buf, out.buf, active, b->n, b->n_terminals, b->n_joints,
                      chunk > 0 ? chunk : 1, 0};
    Py_BEGIN_ALLOW_THREADS
    if (pool != NULL) pool_run(pool, &job);
    else tick_work(&job);
    Py_END_ALLOW_THREADS
    b->busy = 0;
    PyBuffer_Release(&out);
    if (active != NULL) PyBuffer_Release(&act);
    PyBuffer_Release(&in);
    return res;
}

static PyObject *batch_reset(ctrl_batch_t *b, PyObject *unused)
{
    (void)unused;
    if (batch_enter(b) < 0) return NULL;
    for (Py_ssize_t k = 0; k < b->n; k++) nv_ctrl_reset(&b->ctrl[k]);
    Py_RETURN_NONE;
}

static PyObject *batch_unit_outputs(ctrl_batch_t *b, PyObject *unused)
{
    (void)unused;
    if (batch_enter(b) < 0) return NULL;
    Py_buffer out;
    PyObject *res = new_int32_matrix(b->n, b->n_joints, &out);
    if (res == NULL) return NULL;
    q16_t *y = out.buf;
    for (Py_ssize_t k = 0; k < b->n; k++)
        for (uint8_t j = 0; j < b->n_joints; j++)
            y[k * b->n_joints + j] = nv_ctrl_unit_output(&b->ctrl[k], j);
    PyBuffer_Release(&out);
    return res;
}

static PyObject *batch_feeds(ctrl_batch_t *b, PyObject *unused)
{
    (void)unused;
    if (batch_enter(b) < 0) return NULL;
    Py_buffer out;
    PyObject *res = new_int32_matrix(b->n, b->n_neurons, &out);
    if (res == NULL) return NULL;
    q16_t *y = out.buf;
    for (Py_ssize_t k = 0; k < b->n; k++)
        memcpy(y + k * b->n_neurons, b->ctrl[k].feed, sizeof(q16_t) * b->n_neurons);
    PyBuffer_Release(&out);
    return res;
}

static PyObject *batch_get_n(ctrl_batch_t *b, void *c) { (void)c; return PyLong_FromSsize_t(b->n); }
static PyObject *batch_get_joints(ctrl_batch_t *b, void *c) { (void)c; return PyLong_FromLong(b->n_joints); }
static PyObject *batch_get_neurons(ctrl_batch_t *b, void *c) { (void)c; return PyLong_FromLong(b->n_neurons); }
static PyObject *batch_get_terms(ctrl_batch_t *b, void *c) { (void)c; return PyLong_FromLong(b->n_terminals); }

static PyMethodDef batch_methods[] = {
    {"tick", (PyCFunction)(void (*)(void))batch_tick, METH_VARARGS | METH_KEYWORDS,
     "tick(terminals: int32 (n, n_terminals), active=None, nthread=1) -> int32 (n, n_joints): one "
     "nv_ctrl_tick of every controller (or of those where the bool/uint8 (n,) array active is "
     "true; the others keep their state and report its targets); joint targets in Q16 radians. "
     "nthread > 1 splits the batch over that many threads; the result is the same."},
    {"reset", (PyCFunction)batch_reset, METH_NOARGS, "reset(): nv_ctrl_reset of every controller."},
    {"unit_outputs", (PyCFunction)batch_unit_outputs, METH_NOARGS,
     "unit_outputs() -> int32 (n, n_joints): y_ext - y_flex per joint (Q16)."},
    {"feeds", (PyCFunction)batch_feeds, METH_NOARGS,
     "feeds() -> int32 (n, n_neurons): the last tick's feed_i() values (Q16)."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef batch_getset[] = {
    {"n", (getter)batch_get_n, NULL, "number of controllers", NULL},
    {"n_joints", (getter)batch_get_joints, NULL, "joints per controller", NULL},
    {"n_neurons", (getter)batch_get_neurons, NULL, "neurons per controller (2 per joint)", NULL},
    {"n_terminals", (getter)batch_get_terms, NULL, "sensor terminals per controller", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject ctrl_batch_type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "nervo._nvcore.CtrlBatch",
    .tp_basicsize = sizeof(ctrl_batch_t),
    .tp_dealloc = (destructor)batch_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "N controllers loaded from gait images, stepped together (see CtrlBatch()).",
    .tp_methods = batch_methods,
    .tp_getset = batch_getset,
};

/* CtrlBatch(images, expect_body=None): a factory function, since the module's tables hold
 * functions only (nvcore_module.c). */
static PyObject *py_ctrl_batch(PyObject *self, PyObject *args, PyObject *kw)
{
    (void)self;
    static char *kwlist[] = {"images", "expect_body", NULL};
    PyObject *images, *body = Py_None;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O|O", kwlist, &images, &body)) return NULL;
    if (ctrl_batch_type.tp_flags & Py_TPFLAGS_READY) {
        /* ready */
    } else if (PyType_Ready(&ctrl_batch_type) < 0) {
        return NULL;
    }
    nv_body_sig_t sig;
    int has = 0;
    if (parse_body(body, &sig, &has) < 0) return NULL;
    PyObject *seq = PySequence_Fast(images, "images must be a list of gait images (bytes)");
    if (seq == NULL) return NULL;
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n == 0) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "CtrlBatch needs at least one gait image");
        return NULL;
    }
    ctrl_batch_t *b = PyObject_New(ctrl_batch_t, &ctrl_batch_type);
    if (b == NULL) {
        Py_DECREF(seq);
        return NULL;
    }
    b->n = n;
    b->busy = 0;
    b->pool = NULL;
    b->pool_nthread = 0;
    b->ctrl = PyMem_Calloc((size_t)n, sizeof *b->ctrl);
    b->image = PyMem_Calloc((size_t)n, sizeof *b->image);
    if (b->ctrl == NULL || b->image == NULL) {
        Py_DECREF(seq);
        Py_DECREF(b);
        return PyErr_NoMemory();
    }
    for (Py_ssize_t k = 0; k < n; k++) {
        Py_buffer img;
        if (PyObject_GetBuffer(PySequence_Fast_GET_ITEM(seq, k), &img, PyBUF_C_CONTIGUOUS) < 0) {
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError, "gait image %zd is not a bytes-like object", k);
            goto fail;
        }
        b->image[k] = PyMem_Malloc(img.len > 0 ? (size_t)img.len : 1u);
        if (b->image[k] == NULL) {
            PyBuffer_Release(&img);
            PyErr_NoMemory();
            goto fail;
        }
        memcpy(b->image[k], img.buf, (size_t)img.len);
        const size_t len = (size_t)img.len;
        PyBuffer_Release(&img);
        nv_gait_detail_t detail;
        nv_gait_err_t err =
            nv_gait_load_ex(b->image[k], len, has ? &sig : NULL, &b->ctrl[k], &detail, NULL);
        if (err != NV_GAIT_OK) {
            char text[256];
            nv_gait_describe(err, &detail, text, sizeof text);
            raise_with_attrs(PyUnicode_FromFormat("gait image %zd: %s", k, text), "index",
                             PyLong_FromSsize_t(k), "code", PyLong_FromLong((long)err), "text",
                             PyUnicode_FromString(text));
            goto fail;
        }
        const nv_ctrl_t *c = &b->ctrl[k];
        if (k == 0) {
            b->n_joints = c->n_joints;
            b->n_neurons = c->cpg.n;
            b->n_terminals = c->n_terminals;
        } else if (c->n_joints != b->n_joints || c->n_terminals != b->n_terminals) {
            PyErr_Format(PyExc_ValueError, "gait image %zd has %u joints and %u terminals, image 0 "
                         "%u and %u: a batch steps controllers of one shape (pass expect_body)",
                         k, (unsigned)c->n_joints, (unsigned)c->n_terminals,
                         (unsigned)b->n_joints, (unsigned)b->n_terminals);
            goto fail;
        }
    }
    Py_DECREF(seq);
    return (PyObject *)b;
fail:
    Py_DECREF(seq);
    Py_DECREF(b);
    return NULL;
}

PyMethodDef nv_bind_gait_methods[] = {
    {"gait_verify", (PyCFunction)(void (*)(void))py_gait_verify, METH_VARARGS | METH_KEYWORDS,
     "gait_verify(image: bytes, expect_body=None) -> (code, text): every check of nv_gait_load "
     "(code 0, 'ok' if it loads). expect_body: None, (body_name, servo_ids, n_terminals), or an "
     "object with those attributes."},
    {"gait_decode", py_gait_decode, METH_VARARGS,
     "gait_decode(image) -> dict: checks 1-10 of nv_gait.h, then the fields as nv_gait_decode "
     "reads them (reals as Q16 ints, servo_ids as bytes). ValueError(.code, .text) if refused."},
    {"gait_strerror", py_gait_strerror, METH_VARARGS, "gait_strerror(code) -> str: nv_gait_strerror."},
    {"CtrlBatch", (PyCFunction)(void (*)(void))py_ctrl_batch, METH_VARARGS | METH_KEYWORDS,
     "CtrlBatch(images: list[bytes], expect_body=None): N controllers, one per gait image, loaded "
     "by nv_gait_load (ValueError with .index, .code, .text if one is refused). Methods tick, "
     "reset, unit_outputs, feeds; properties n, n_joints, n_neurons, n_terminals."},
    {NULL, NULL, 0, NULL},
};
