/* episode_module.c - nervo._nvepisode: the episode kernel (nv_episode.c) on an mjBatch.
 *
 * Kernel(model_address, nsim, nthread) makes a batch of nsim simulations of a copy of the
 * model (mjb_makeBatch, not persistent: one mjData per thread). expand(name) and set_const()
 * give per-simulation model fields, as mujoco.batch.Batch's do (domain randomization).
 * start(images, cfg) loads one controller per simulation (nv_gait_load) and the run's
 * description; run(until) advances every running simulation to tick `until` through
 * mjb_apply, so each of the batch's threads runs whole stretches of its simulations' episodes
 * with the GIL released, and returns how many still run. The results go straight into the
 * numpy arrays given in cfg. sim/evaluator/episode_kernel.py is the only caller.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/ndarraytypes.h>
#include <numpy/ufuncobject.h>

#include <math.h>
#include <string.h>

#include <mujoco/mjbatch.h>
#include <mujoco/mujoco.h>

#include "nv_episode.h"
#include "nv_gait.h"

/* ---- numpy's loops for atan2 and asin ------------------------------------------------- */
static PyUFuncGenericFunction np_atan2_loop, np_asin_loop;
static void *np_atan2_data, *np_asin_data;

static double call_np_atan2(double y, double x)
{
    double out;
    char *args[3] = {(char *)&y, (char *)&x, (char *)&out};
    npy_intp n = 1, steps[3] = {sizeof(double), sizeof(double), sizeof(double)};
    np_atan2_loop(args, &n, steps, np_atan2_data);
    return out;
}

static double call_np_asin(double x)
{
    double out;
    char *args[2] = {(char *)&x, (char *)&out};
    npy_intp n = 1, steps[2] = {sizeof(double), sizeof(double)};
    np_asin_loop(args, &n, steps, np_asin_data);
    return out;
}

/* the float64 loop of numpy ufunc `name`, with nargs operands */
static int find_loop(PyObject *np, const char *name, int nargs, PyUFuncGenericFunction *fn,
                     void **data)
{
    PyObject *u = PyObject_GetAttrString(np, name);
    if (u == NULL) return -1;
    PyUFuncObject *uf = (PyUFuncObject *)u;
    int found = 0;
    if (uf->nin + uf->nout == nargs) {
        for (int i = 0; i < uf->ntypes && !found; i++) {
            const char *t = uf->types + (size_t)i * nargs;
            int all = 1;
            for (int k = 0; k < nargs; k++) all &= t[k] == NPY_DOUBLE;
            if (all && uf->functions[i] != NULL) {
                *fn = uf->functions[i];
                *data = uf->data != NULL ? uf->data[i] : NULL;
                found = 1;
            }
        }
    }
    Py_DECREF(u);
    if (!found) PyErr_Format(PyExc_RuntimeError, "numpy.%s has no float64 loop", name);
    return found ? 0 : -1;
}

/* ---- the Kernel object ---------------------------------------------------------------- */
#define MAX_BUFS 16

typedef struct {
    PyObject_HEAD
    mjBatch *b;
    int nsim;
    int ready;
    nv_ep_cfg_t cfg;
    nv_ep_sim_t *sim;
    uint8_t **image;
    nv_ep_out_t out;
    Py_buffer buf[MAX_BUFS];
    int nbuf;
    int *ids;
    int64_t *profile_ns;     /* cfg["profile_ns"]: the simulations' ns[], summed by run() */
    int busy;                /* run() is in mjb_apply, the GIL released */
} kernel_t;

static int kernel_enter(kernel_t *k)
{
    if (k->busy) {
        PyErr_SetString(PyExc_RuntimeError, "Kernel is running in another thread; use one "
                        "Kernel per thread");
        return -1;
    }
    return 0;
}

static void release(kernel_t *k)
{
    if (k->sim != NULL)
        for (int s = 0; s < k->nsim; s++) nv_regform_free(&k->sim[s].rf);
    for (int i = 0; i < k->nbuf; i++) PyBuffer_Release(&k->buf[i]);
    k->nbuf = 0;
    if (k->image != NULL) {
        for (int s = 0; s < k->nsim; s++) PyMem_Free(k->image[s]);
        PyMem_Free(k->image);
        k->image = NULL;
    }
    k->ready = 0;
}

static void kernel_dealloc(kernel_t *k)
{
    release(k);
    PyMem_Free(k->sim);
    PyMem_Free(k->ids);
    if (k->b != NULL) mjb_deleteBatch(k->b);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static PyObject *kernel_new(PyTypeObject *type, PyObject *args, PyObject *kw)
{
    static char *kwlist[] = {"model_address", "nsim", "nthread", NULL};
    unsigned long long addr;
    int nsim, nthread;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "Kii", kwlist, &addr, &nsim, &nthread))
        return NULL;
    if (nsim < 1 || nthread < 1) {
        PyErr_SetString(PyExc_ValueError, "nsim and nthread must be >= 1");
        return NULL;
    }
    kernel_t *k = (kernel_t *)type->tp_alloc(type, 0);
    if (k == NULL) return NULL;
    k->nsim = nsim;
    k->sim = PyMem_Calloc((size_t)nsim, sizeof *k->sim);
    k->ids = PyMem_Calloc((size_t)nsim, sizeof *k->ids);
    if (k->sim == NULL || k->ids == NULL) {
        Py_DECREF(k);
        return PyErr_NoMemory();
    }
    mjBatchConfig config;
    mjb_defaultConfig(&config);
    config.nthread = nthread;
    config.persistent = 0;
    char error[512] = "";
    Py_BEGIN_ALLOW_THREADS
    k->b = mjb_makeBatch((const mjModel *)(uintptr_t)addr, nsim, &config, error, sizeof error);
    Py_END_ALLOW_THREADS
    if (k->b == NULL) {
        PyErr_Format(PyExc_RuntimeError, "mjb_makeBatch: %s", error);
        Py_DECREF(k);
        return NULL;
    }
    return (PyObject *)k;
}

/* expand(name) -> (memoryview of nsim x size elements, size, elemsize) */
static PyObject *kernel_expand(kernel_t *k, PyObject *args)
{
    const char *name;
    if (!PyArg_ParseTuple(args, "s", &name)) return NULL;
    if (kernel_enter(k) < 0) return NULL;
    int size = 0, elemsize = 0;
    void *p = mjb_expand(k->b, name, &size, &elemsize);
    if (p == NULL) return PyErr_Format(PyExc_ValueError, "%s cannot be expanded", name);
    PyObject *mv = PyMemoryView_FromMemory(p, (Py_ssize_t)k->nsim * size * elemsize, PyBUF_WRITE);
    if (mv == NULL) return NULL;
    return Py_BuildValue("Nii", mv, size, elemsize);
}

static PyObject *kernel_set_const(kernel_t *k, PyObject *unused)
{
    (void)unused;
    if (kernel_enter(k) < 0) return NULL;
    int failed;
    k->busy = 1;
    Py_BEGIN_ALLOW_THREADS
    failed = mjb_setConst(k->b, NULL, 0);
    Py_END_ALLOW_THREADS
    k->busy = 0;
    if (failed) {
        const int *st = mjb_status(k->b);
        int s = 0;
        while (s < k->nsim && st[s] == 0) s++;
        return PyErr_Format(PyExc_RuntimeError, "mj_setConst failed in %d simulations (%d: %s)",
                            failed, s, s < k->nsim ? mjb_error(k->b, s) : "");
    }
    Py_RETURN_NONE;
}

/* ---- cfg parsing ---------------------------------------------------------------------- */
static PyObject *item(PyObject *cfg, const char *key)
{
    PyObject *v = PyDict_GetItemString(cfg, key);
    if (v == NULL) PyErr_Format(PyExc_KeyError, "episode cfg needs %s", key);
    return v;
}

static int get_int(PyObject *cfg, const char *key, int *out)
{
    PyObject *v = item(cfg, key);
    if (v == NULL) return -1;
    long x = PyLong_AsLong(v);
    if (x == -1 && PyErr_Occurred()) return -1;
    *out = (int)x;
    return 0;
}

static int get_double(PyObject *cfg, const char *key, double *out)
{
    PyObject *v = item(cfg, key);
    if (v == NULL) return -1;
    *out = PyFloat_AsDouble(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

/* a sequence of numbers into n int64 (as_double 0) or doubles (1); returns its length */
static int get_seq(PyObject *cfg, const char *key, void *out, int cap, int as_double)
{
    PyObject *v = item(cfg, key);
    if (v == NULL) return -1;
    PyObject *seq = PySequence_Fast(v, key);
    if (seq == NULL) return -1;
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n > cap) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "episode cfg %s: %zd values, at most %d", key, n, cap);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *x = PySequence_Fast_GET_ITEM(seq, i);
        if (as_double) {
            ((double *)out)[i] = PyFloat_AsDouble(x);
        } else {
            ((int64_t *)out)[i] = PyLong_AsLongLong(x);
        }
        if (PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return (int)n;
}

static int get_ints(PyObject *cfg, const char *key, int *out, int cap)
{
    int64_t tmp[NV_MAX_TERMINALS + NV_EP_MAX_TOUCH];
    const int n = get_seq(cfg, key, tmp, cap, 0);
    for (int i = 0; i < n; i++) out[i] = (int)tmp[i];
    return n;
}

/* a C-contiguous buffer of cfg[key] with count items of itemsize bytes (writable if asked);
 * NULL without an error if the key holds None and may */
static void *get_buf(kernel_t *k, PyObject *cfg, const char *key, Py_ssize_t count,
                     Py_ssize_t itemsize, int writable, int may_none, int *err)
{
    PyObject *v = item(cfg, key);
    if (v == NULL) {
        *err = 1;
        return NULL;
    }
    if (v == Py_None && may_none) return NULL;
    if (k->nbuf >= MAX_BUFS) {
        PyErr_SetString(PyExc_RuntimeError, "episode cfg: too many buffers");
        *err = 1;
        return NULL;
    }
    Py_buffer *b = &k->buf[k->nbuf];
    if (PyObject_GetBuffer(v, b, PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0)) < 0) {
        *err = 1;
        return NULL;
    }
    k->nbuf++;
    if (b->itemsize != itemsize || b->len != count * itemsize) {
        PyErr_Format(PyExc_ValueError, "episode cfg %s: need %zd items of %zd bytes, got %zd "
                     "bytes of %zd", key, count, itemsize, b->len, b->itemsize);
        *err = 1;
        return NULL;
    }
    return b->buf;
}

static int parse_cfg(kernel_t *k, PyObject *cfg)
{
    nv_ep_cfg_t *c = &k->cfg;
    memset(c, 0, sizeof *c);
    const Py_ssize_t n = k->nsim;
    int64_t tmp[NV_MAX_JOINTS];
    if (get_int(cfg, "mode", &c->mode) || get_int(cfg, "nj", &c->nj) ||
        get_int(cfg, "nt", &c->nt) || get_int(cfg, "nstep", &c->nstep) ||
        get_int(cfg, "nticks", &c->nticks) || get_int(cfg, "stop_on_fall", &c->stop_on_fall) ||
        get_int(cfg, "use_energy", &c->energy) || get_int(cfg, "cog_x", &c->cog_x) ||
        get_int(cfg, "tilt", &c->tilt) || get_double(cfg, "tilt_cos_max", &c->tilt_cos_max))
        return -1;
    if (c->nj < 1 || c->nj > (int)NV_MAX_JOINTS || c->nt > (int)NV_MAX_TERMINALS ||
        c->nstep < 1 || c->nticks < 0) {
        PyErr_SetString(PyExc_ValueError, "episode cfg: nj, nt, nstep or nticks out of range");
        return -1;
    }
    if ((c->ntouch = get_ints(cfg, "touch", c->touch, NV_EP_MAX_TOUCH)) < 0) return -1;
    int err = 0;
    k->out.x_start = get_buf(k, cfg, "x_start", n, 8, 1, 0, &err);
    k->out.x_end = get_buf(k, cfg, "x_end", n, 8, 1, 0, &err);
    k->out.energy = get_buf(k, cfg, "energy", n, 8, 1, 0, &err);
    k->out.steps = get_buf(k, cfg, "steps", n, 8, 1, 0, &err);
    k->out.fell = get_buf(k, cfg, "fell", n, 1, 1, 0, &err);
    k->out.diverged = get_buf(k, cfg, "diverged", n, 1, 1, 0, &err);
    k->out.active = get_buf(k, cfg, "active", n, 1, 1, 0, &err);
    k->profile_ns = get_buf(k, cfg, "profile_ns", 3, 8, 1, 0, &err);
    if (err || get_int(cfg, "profile", &c->profile) || get_int(cfg, "regform", &c->regform))
        return -1;
    const int nj = c->nj;
    if (c->mode == NV_EP_THESIS) {
        if (get_ints(cfg, "term_kind", c->term_kind, c->nt) != c->nt ||
            get_ints(cfg, "term_a", c->term_a, c->nt) != c->nt ||
            get_ints(cfg, "term_b", c->term_b, c->nt) != c->nt ||
            get_ints(cfg, "jq_adr", c->jq_adr, nj) != nj ||
            get_seq(cfg, "jlo", c->jlo, nj, 1) != nj || get_seq(cfg, "jhi", c->jhi, nj, 1) != nj)
            goto bad_len;
        c->offsets = get_buf(k, cfg, "offsets", n * nj, 8, 0, 1, &err);
        c->start_qvel = get_buf(k, cfg, "start_qvel", n * nj, 8, 0, 1, &err);
        if (!err && c->start_qvel != NULL && get_ints(cfg, "jd_adr", c->jd_adr, nj) != nj)
            goto bad_len;
        return err ? -1 : 0;
    }
    if (c->mode != NV_EP_SERVO) {
        PyErr_Format(PyExc_ValueError, "episode cfg: unknown mode %d", c->mode);
        return -1;
    }
    int64_t nstd[2];
    if (get_ints(cfg, "q_adr", c->q_adr, nj) != nj || get_ints(cfg, "qd_adr", c->qd_adr, nj) != nj ||
        get_ints(cfg, "f_adr", c->f_adr, nj) != nj ||
        get_seq(cfg, "direction", c->direction, nj, 1) != nj ||
        get_seq(cfg, "zero", c->zero, nj, 1) != nj ||
        get_seq(cfg, "ticks_per_rad", c->ticks_per_rad, nj, 1) != nj ||
        get_seq(cfg, "vel_unit", c->vel_unit, nj, 1) != nj ||
        get_seq(cfg, "load_unit", c->load_unit, nj, 1) != nj ||
        get_seq(cfg, "back_emf", c->back_emf, nj, 1) != nj ||
        get_seq(cfg, "tick_min", c->tick_min, nj, 0) != nj ||
        get_seq(cfg, "tick_max", c->tick_max, nj, 0) != nj ||
        get_seq(cfg, "vel_limit", c->vel_limit, nj, 0) != nj ||
        get_seq(cfg, "load_limit", c->load_limit, nj, 0) != nj ||
        get_seq(cfg, "goal_min", c->goal_min, nj, 0) != nj ||
        get_seq(cfg, "goal_max", c->goal_max, nj, 0) != nj ||
        get_seq(cfg, "lo_q16", c->lo_q16, nj, 0) != nj ||
        get_seq(cfg, "hi_q16", c->hi_q16, nj, 0) != nj ||
        get_seq(cfg, "step_soft_q16", nstd, 2, 0) != 2)
        goto bad_len;
    c->step_q16 = nstd[0];
    c->soft_q16 = nstd[1];
    if (get_seq(cfg, "servo_model", tmp, nj, 0) != nj) goto bad_len;
    for (int j = 0; j < nj; j++) {
        c->sj[j].model = (uint16_t)tmp[j];
        c->sj[j].direction = (int8_t)c->direction[j];
        c->sj[j].zero_ticks = (int16_t)c->zero[j];
        c->sj[j].min_ticks = (int16_t)c->goal_min[j];
        c->sj[j].max_ticks = (int16_t)c->goal_max[j];
        if (nv_servo_model_find(c->sj[j].model) == NULL) {
            PyErr_Format(PyExc_ValueError, "servo model %u unknown to the firmware",
                         (unsigned)c->sj[j].model);
            return -1;
        }
    }
    unsigned long long seed;
    PyObject *sv = item(cfg, "trial_seed");
    if (sv == NULL) return -1;
    seed = PyLong_AsUnsignedLongLongMask(sv);
    if (PyErr_Occurred()) return -1;
    c->noise_key = nv_ep_noise_key((uint64_t)seed);
    if (get_int(cfg, "loads", &c->loads) || get_int(cfg, "imu", &c->imu) ||
        get_int(cfg, "imu_quat", &c->imu_quat) || get_int(cfg, "imu_gyro", &c->imu_gyro) ||
        get_double(cfg, "deg16_rad", &c->deg16_rad) || get_double(cfg, "dt_tick", &c->dt_tick) ||
        get_double(cfg, "angle_std", &c->angle_std) || get_double(cfg, "vel_std", &c->vel_std))
        return -1;
    if (c->nt != 2 * nj + nj * (c->loads != 0) + 4 * (c->imu != 0)) {
        PyErr_SetString(PyExc_ValueError, "episode cfg: nt does not match the terminal set");
        return -1;
    }
    c->trial = get_buf(k, cfg, "trial", n, 8, 0, 0, &err);
    c->latency = get_buf(k, cfg, "latency", n, 8, 0, 0, &err);
    c->half_play = get_buf(k, cfg, "half_play", n * nj, 8, 0, 0, &err);
    c->init_q16 = get_buf(k, cfg, "init_q16", n * nj, 8, 0, 0, &err);
    c->refused = get_buf(k, cfg, "refused", n, 1, 0, 0, &err);
    if (err) return -1;
    for (Py_ssize_t s = 0; s < n; s++)
        if (c->latency[s] < 0 || c->latency[s] >= NV_EP_RING) {
            PyErr_Format(PyExc_ValueError, "latency of simulation %zd must be 0..%d", s,
                         NV_EP_RING - 1);
            return -1;
        }
    return 0;
bad_len:
    if (!PyErr_Occurred())
        PyErr_SetString(PyExc_ValueError, "episode cfg: a per-joint or per-terminal list has "
                        "the wrong length");
    return -1;
}

/* start(images, cfg): a controller per simulation, the run's description; returns how many
 * simulations run their feeds in register form (cfg.regform, and not too large for it) */
static PyObject *kernel_start(kernel_t *k, PyObject *args)
{
    PyObject *images, *cfg;
    if (!PyArg_ParseTuple(args, "OO!", &images, &PyDict_Type, &cfg)) return NULL;
    if (kernel_enter(k) < 0) return NULL;
    release(k);
    if (parse_cfg(k, cfg) < 0) {
        release(k);
        return NULL;
    }
    PyObject *seq = PySequence_Fast(images, "images must be a list of gait images (bytes)");
    if (seq == NULL) {
        release(k);
        return NULL;
    }
    if (PySequence_Fast_GET_SIZE(seq) != k->nsim) {
        Py_DECREF(seq);
        release(k);
        return PyErr_Format(PyExc_ValueError, "%d simulations need %d images", k->nsim, k->nsim);
    }
    k->image = PyMem_Calloc((size_t)k->nsim, sizeof *k->image);
    if (k->image == NULL) goto nomem;
    memset(k->sim, 0, sizeof *k->sim * (size_t)k->nsim);
    for (int s = 0; s < k->nsim; s++) {
        Py_buffer img;
        if (PyObject_GetBuffer(PySequence_Fast_GET_ITEM(seq, s), &img, PyBUF_C_CONTIGUOUS) < 0)
            goto fail;
        k->image[s] = PyMem_Malloc(img.len > 0 ? (size_t)img.len : 1u);
        if (k->image[s] == NULL) {
            PyBuffer_Release(&img);
            goto nomem;
        }
        memcpy(k->image[s], img.buf, (size_t)img.len);
        const size_t len = (size_t)img.len;
        PyBuffer_Release(&img);
        nv_gait_detail_t detail;
        const nv_gait_err_t e = nv_gait_load_ex(k->image[s], len, NULL, &k->sim[s].ctrl, &detail,
                                                NULL);
        if (e != NV_GAIT_OK) {
            char text[256];
            nv_gait_describe(e, &detail, text, sizeof text);
            PyErr_Format(PyExc_ValueError, "gait image %d: %s", s, text);
            goto fail;
        }
        if (k->sim[s].ctrl.n_joints != k->cfg.nj || k->sim[s].ctrl.n_terminals != k->cfg.nt) {
            PyErr_Format(PyExc_ValueError, "gait image %d has %u joints and %u terminals, the "
                         "run %d and %d", s, (unsigned)k->sim[s].ctrl.n_joints,
                         (unsigned)k->sim[s].ctrl.n_terminals, k->cfg.nj, k->cfg.nt);
            goto fail;
        }
        if (k->cfg.regform && nv_regform_build(&k->sim[s].rf, &k->sim[s].ctrl) < 0) goto nomem;
        k->out.x_start[s] = k->out.x_end[s] = NAN;
        k->out.energy[s] = 0.0;
        k->out.steps[s] = 0;
        k->out.fell[s] = k->out.diverged[s] = 0;
        k->out.active[s] = 1;
        k->sim[s].active = 1;
    }
    Py_DECREF(seq);
    k->ready = 1;
    int in_regform = 0;   /* what start returns: the simulations whose feeds run in register form */
    for (int s = 0; s < k->nsim; s++) in_regform += k->sim[s].rf.val != NULL;
    return PyLong_FromLong(in_regform);
nomem:
    PyErr_NoMemory();
fail:
    Py_DECREF(seq);
    release(k);
    return NULL;
}

typedef struct {
    kernel_t *k;
    int until;
} run_arg_t;

static void run_one(const mjModel *m, mjData *d, int s, void *arg)
{
    const run_arg_t *a = arg;
    kernel_t *k = a->k;
    nv_ep_run(&k->cfg, &k->sim[s], &k->out, s, m, d, a->until);
}

/* run(until) -> simulations still running after every one reached tick `until` */
static PyObject *kernel_run(kernel_t *k, PyObject *args)
{
    int until;
    if (!PyArg_ParseTuple(args, "i", &until)) return NULL;
    if (kernel_enter(k) < 0) return NULL;
    if (!k->ready) {
        PyErr_SetString(PyExc_RuntimeError, "Kernel.run before start");
        return NULL;
    }
    if (until > k->cfg.nticks) until = k->cfg.nticks;
    int nid = 0;
    for (int s = 0; s < k->nsim; s++)
        if (k->sim[s].active) k->ids[nid++] = s;
    run_arg_t a = {k, until};
    if (nid > 0) {
        k->busy = 1;
        Py_BEGIN_ALLOW_THREADS
        mjb_apply(k->b, k->ids, nid, run_one, &a, 1);
        Py_END_ALLOW_THREADS
        k->busy = 0;
        const int *st = mjb_status(k->b);
        for (int i = 0; i < nid; i++)
            if (st[k->ids[i]] != 0) nv_ep_raised(&k->sim[k->ids[i]], &k->out, k->ids[i]);
    }
    int left = 0;
    for (int s = 0; s < k->nsim; s++) left += k->sim[s].active;
    for (int i = 0; i < 3; i++) {
        k->profile_ns[i] = 0;
        for (int s = 0; s < k->nsim; s++) k->profile_ns[i] += k->sim[s].ns[i];
    }
    return PyLong_FromLong(left);
}

static PyObject *kernel_get_nsim(kernel_t *k, void *c) { (void)c; return PyLong_FromLong(k->nsim); }
static PyObject *kernel_get_nthread(kernel_t *k, void *c)
{
    (void)c;
    return PyLong_FromLong(mjb_nthread(k->b));
}

static PyMethodDef kernel_methods[] = {
    {"expand", (PyCFunction)kernel_expand, METH_VARARGS,
     "expand(name) -> (memoryview, size, elemsize): mjb_expand, nsim x size elements."},
    {"set_const", (PyCFunction)kernel_set_const, METH_NOARGS, "set_const(): mjb_setConst."},
    {"start", (PyCFunction)kernel_start, METH_VARARGS,
     "start(images, cfg): one controller per simulation and the run (sim/evaluator/episode_kernel.py)."},
    {"run", (PyCFunction)kernel_run, METH_VARARGS,
     "run(until) -> n running: advance every running simulation to tick until."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef kernel_getset[] = {
    {"nsim", (getter)kernel_get_nsim, NULL, "simulations", NULL},
    {"nthread", (getter)kernel_get_nthread, NULL, "threads, the caller's included", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject kernel_type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "nervo._nvepisode.Kernel",
    .tp_basicsize = sizeof(kernel_t),
    .tp_dealloc = (destructor)kernel_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Kernel(model_address, nsim, nthread): episodes of nsim simulations in C.",
    .tp_methods = kernel_methods,
    .tp_getset = kernel_getset,
    .tp_new = kernel_new,
};

/* ---- module-level helpers: the noise, for sim/world/counter_rng.py's test ------------------- */
static PyObject *py_noise(PyObject *self, PyObject *args)
{
    (void)self;
    unsigned long long seed, trial, tick, lane;
    if (!PyArg_ParseTuple(args, "KKKK", &seed, &trial, &tick, &lane)) return NULL;
    return PyFloat_FromDouble(nv_ep_noise(nv_ep_noise_key(seed), trial, tick, lane));
}

static PyObject *py_atan2(PyObject *self, PyObject *args)
{
    (void)self;
    double y, x;
    if (!PyArg_ParseTuple(args, "dd", &y, &x)) return NULL;
    return PyFloat_FromDouble(nv_ep_atan2(y, x));
}

static PyMethodDef module_methods[] = {
    {"noise", py_noise, METH_VARARGS,
     "noise(seed, trial, tick, lane) -> float: the kernel's counter-based unit noise."},
    {"atan2", py_atan2, METH_VARARGS, "atan2(y, x): the kernel's atan2 (numpy's loop)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "nervo._nvepisode",
    "The evaluators' episode loop in C (sim/kernel/, sim/evaluator/episode_kernel.py).", -1,
    module_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__nvepisode(void)
{
    PyObject *np = PyImport_ImportModule("numpy");
    if (np == NULL) return NULL;
    if (find_loop(np, "arctan2", 3, &np_atan2_loop, &np_atan2_data) < 0 ||
        find_loop(np, "arcsin", 2, &np_asin_loop, &np_asin_data) < 0) {
        Py_DECREF(np);
        return NULL;
    }
    Py_DECREF(np);
    nv_ep_atan2 = call_np_atan2;
    nv_ep_asin = call_np_asin;
    if (PyType_Ready(&kernel_type) < 0) return NULL;
    PyObject *mod = PyModule_Create(&module);
    if (mod == NULL) return NULL;
    Py_INCREF(&kernel_type);
    if (PyModule_AddObject(mod, "Kernel", (PyObject *)&kernel_type) < 0) {
        Py_DECREF(&kernel_type);
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
