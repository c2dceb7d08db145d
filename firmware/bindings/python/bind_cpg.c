/* bind_cpg.c - nervo._nvcore.Controller: the controller of firmware/core/nv_ctrl.h, for Python.
 *
 * Thin: parameters go in as Q16.16 ints (host/gait/cpg.py converts reals with nervo.host.fixed.to_q16),
 * nv_ctrl_init checks them, nv_ctrl_tick computes. Arrays come in through the buffer protocol
 * (any C-contiguous int32 buffer) or as sequences of ints, and go out as numpy int32 arrays made
 * through numpy's Python API, so the build needs no numpy headers.
 *
 * nvcore_module.c merges method tables only, so `Controller` is a factory function in the table;
 * the objects it returns are of the type nervo._nvcore.Controller (also reachable as
 * _nvcore.controller_type()). run() and tick_batch() release the GIL: do not tick one
 * Controller from two threads at once.
 */
#include "nvcore_bind.h"

#include <string.h>

#include "nv_cpg.h"
#include "nv_ctrl.h"

typedef struct {
    PyObject_HEAD
    nv_ctrl_t ctrl;
    PyObject *programs;     /* tuple of the bytes objects nv_ctrl_t points into (kept alive) */
} ControllerObject;

static PyTypeObject ControllerType;

/* ---- arrays in and out ------------------------------------------------------------------- */

static PyObject *np_empty_fn;   /* numpy.empty, looked up once */

static PyObject *new_int32_array(Py_ssize_t rows, Py_ssize_t cols)
{
    if (np_empty_fn == NULL) {
        PyObject *np = PyImport_ImportModule("numpy");
        if (np == NULL) return NULL;
        np_empty_fn = PyObject_GetAttrString(np, "empty");
        Py_DECREF(np);
        if (np_empty_fn == NULL) return NULL;
    }
    PyObject *shape = rows < 0 ? Py_BuildValue("(n)", cols) : Py_BuildValue("(nn)", rows, cols);
    if (shape == NULL) return NULL;
    PyObject *out = PyObject_CallFunction(np_empty_fn, "(Os)", shape, "int32");
    Py_DECREF(shape);
    return out;
}

/* A 1-D numpy int32 array holding n values copied from src. */
static PyObject *int32_array_from(const q16_t *src, Py_ssize_t n)
{
    PyObject *out = new_int32_array(-1, n);
    if (out == NULL) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(out, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        Py_DECREF(out);
        return NULL;
    }
    if (n > 0) memcpy(view.buf, src, (size_t)n * sizeof(q16_t));
    PyBuffer_Release(&view);
    return out;
}

/* Read exactly n Q16 values from an int32 buffer or a sequence of ints into out. */
static int read_q16_vector(PyObject *obj, q16_t *out, Py_ssize_t n, const char *name)
{
    if (PyObject_CheckBuffer(obj) && !PyBytes_Check(obj) && !PyByteArray_Check(obj)) {
        Py_buffer view;
        if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) == 0) {
            const char *f = view.format ? view.format : "B";
            if (*f == '<' || *f == '=' || *f == '@') f++;
            int ok = view.itemsize == 4 && (strcmp(f, "i") == 0 || strcmp(f, "l") == 0);
            if (ok && view.len / 4 == n) {
                memcpy(out, view.buf, (size_t)n * sizeof(q16_t));
                PyBuffer_Release(&view);
                return 0;
            }
            PyBuffer_Release(&view);
            if (ok) {
                PyErr_Format(PyExc_ValueError, "%s must hold %zd values, got %zd", name, n,
                             view.len / 4);
                return -1;
            }
            /* another dtype: fall through to the element-wise path, which range-checks */
        } else {
            PyErr_Clear();
        }
    }
    PyObject *seq = PySequence_Fast(obj, "must be a sequence of ints (Q16.16)");
    if (seq == NULL) {
        PyErr_Format(PyExc_TypeError, "%s must be an int32 array or a sequence of ints (Q16.16)",
                     name);
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_ValueError, "%s must hold %zd values, got %zd", name, n,
                     PySequence_Fast_GET_SIZE(seq));
        Py_DECREF(seq);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *idx = PyNumber_Index(PySequence_Fast_GET_ITEM(seq, i));
        if (idx == NULL) {
            PyErr_Format(PyExc_TypeError, "%s[%zd] must be an int (Q16.16); convert reals with "
                         "nervo.host.fixed.to_q16", name, i);
            Py_DECREF(seq);
            return -1;
        }
        long long v = PyLong_AsLongLong(idx);
        Py_DECREF(idx);
        if ((v == -1 && PyErr_Occurred()) || v < NV_Q16_MIN || v > NV_Q16_MAX) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "%s[%zd] is outside Q16.16 [-(2^31-1), 2^31-1]", name,
                         i);
            Py_DECREF(seq);
            return -1;
        }
        out[i] = (q16_t)v;
    }
    Py_DECREF(seq);
    return 0;
}

/* ---- construction ------------------------------------------------------------------------ */

static PyObject *raise_ctrl_error(nv_ctrl_err_t err, const char *detail)
{
    PyObject *exc = PyObject_CallFunction(PyExc_ValueError, "s", "");
    if (exc == NULL) return NULL;
    PyObject *msg = detail ? PyUnicode_FromFormat("controller refused: %s (%s)",
                                                  nv_ctrl_strerror(err), detail)
                           : PyUnicode_FromFormat("controller refused: %s", nv_ctrl_strerror(err));
    PyObject *code = PyLong_FromLong((long)err);
    if (msg != NULL && code != NULL) {
        PyObject *args = PyTuple_Pack(1, msg);
        if (args != NULL) {
            PyObject_SetAttrString(exc, "args", args);
            Py_DECREF(args);
        }
        PyObject_SetAttrString(exc, "code", code);
        PyErr_SetObject(PyExc_ValueError, exc);
    }
    Py_XDECREF(msg);
    Py_XDECREF(code);
    Py_DECREF(exc);
    return NULL;
}

static PyObject *py_controller(PyObject *self, PyObject *args, PyObject *kw)
{
    (void)self;
    static char *kwlist[] = {"step_us", "tau_s", "T_s", "w", "b", "u0", "lo_rad", "hi_rad",
                             "gain", "consts", "programs", "n_terminals", NULL};
    unsigned long step_us;
    PyObject *tau_o, *T_o, *w_o, *lo_o, *hi_o, *gain_o, *consts_o = Py_None, *prog_o = Py_None;
    long long b, u0;
    int n_terminals = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "kOOOLLOOO|OOi", kwlist, &step_us, &tau_o, &T_o,
                                     &w_o, &b, &u0, &lo_o, &hi_o, &gain_o, &consts_o, &prog_o,
                                     &n_terminals))
        return NULL;
    if (PyType_Ready(&ControllerType) < 0) return NULL;

    static nv_cpg_params_t p;    /* ~4 KB: static to spare the C stack; the GIL serializes */
    memset(&p, 0, sizeof p);
    Py_ssize_t n = PyObject_Length(tau_o);
    if (n < 0) return NULL;
    if (n == 0 || n > (Py_ssize_t)NV_MAX_NEURONS || (n & 1) != 0)
        return raise_ctrl_error(NV_CTRL_ERR_NEURONS, "n_neurons = len(tau_s)");
    if (step_us > 0xFFFFFFFFul) return raise_ctrl_error(NV_CTRL_ERR_STEP, NULL);
    if (b < NV_Q16_MIN || b > NV_Q16_MAX || u0 < NV_Q16_MIN || u0 > NV_Q16_MAX) {
        PyErr_SetString(PyExc_ValueError, "b and u0 must be Q16.16 ints in [-(2^31-1), 2^31-1]");
        return NULL;
    }
    p.n_neurons = (uint8_t)n;
    p.step_us = (uint32_t)step_us;
    p.b = (q16_t)b;
    p.u0 = (q16_t)u0;
    if (read_q16_vector(tau_o, p.tau_s, n, "tau_s") < 0) return NULL;
    if (read_q16_vector(T_o, p.T_s, n, "T_s") < 0) return NULL;
    {
        /* w: n*n values row-major (w[i][j] inhibits i by y_j), flat or as n rows */
        static q16_t wflat[NV_MAX_NEURONS * NV_MAX_NEURONS];
        Py_ssize_t wlen = PyObject_Length(w_o);
        if (wlen < 0) return NULL;
        if (wlen == n) {
            for (Py_ssize_t i = 0; i < n; i++) {
                PyObject *row = PySequence_GetItem(w_o, i);
                if (row == NULL) return NULL;
                int rc = read_q16_vector(row, wflat + i * n, n, "w row");
                Py_DECREF(row);
                if (rc < 0) return NULL;
            }
        } else if (read_q16_vector(w_o, wflat, n * n, "w (n*n, row-major)") < 0) {
            return NULL;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            for (Py_ssize_t j = 0; j < n; j++) p.w[i][j] = wflat[i * n + j];
    }
    nv_joint_map_t joints[NV_MAX_JOINTS];
    q16_t lo[NV_MAX_JOINTS], hi[NV_MAX_JOINTS], gain[NV_MAX_JOINTS];
    Py_ssize_t nj = n / 2;
    if (read_q16_vector(lo_o, lo, nj, "lo_rad") < 0 || read_q16_vector(hi_o, hi, nj, "hi_rad") < 0 ||
        read_q16_vector(gain_o, gain, nj, "gain") < 0)
        return NULL;
    for (Py_ssize_t j = 0; j < nj; j++) {
        joints[j].lo_rad = lo[j];
        joints[j].hi_rad = hi[j];
        joints[j].gain = gain[j];
    }
    q16_t consts[NV_VM_N_CONSTS] = {0};
    if (consts_o != Py_None && read_q16_vector(consts_o, consts, NV_VM_N_CONSTS, "consts") < 0)
        return NULL;
    if (n_terminals < 0 || n_terminals > 255) {
        PyErr_Format(PyExc_ValueError, "n_terminals must be in 0..255, got %d", n_terminals);
        return NULL;
    }

    /* programs: None, or n items each bytes or None; the tuple keeps the bytes alive */
    nv_program_t programs[NV_MAX_NEURONS];
    memset(programs, 0, sizeof programs);
    PyObject *kept;
    if (prog_o == Py_None) {
        kept = PyTuple_New(0);
    } else {
        kept = PySequence_Tuple(prog_o);
        if (kept != NULL && PyTuple_GET_SIZE(kept) != n) {
            PyErr_Format(PyExc_ValueError, "programs must hold %zd entries (bytes or None), got %zd",
                         n, PyTuple_GET_SIZE(kept));
            Py_CLEAR(kept);
        }
    }
    if (kept == NULL) return NULL;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(kept); i++) {
        PyObject *item = PyTuple_GET_ITEM(kept, i);
        if (item == Py_None) continue;
        if (!PyBytes_Check(item)) {
            PyErr_Format(PyExc_TypeError, "programs[%zd] must be bytes or None", i);
            Py_DECREF(kept);
            return NULL;
        }
        Py_ssize_t len = PyBytes_GET_SIZE(item);
        if (len > 0xFFFF) len = 0xFFFF;   /* the verifier refuses it as too long */
        programs[i].code = (const uint8_t *)PyBytes_AS_STRING(item);
        programs[i].len = (uint16_t)len;
    }

    ControllerObject *obj = PyObject_New(ControllerObject, &ControllerType);
    if (obj == NULL) {
        Py_DECREF(kept);
        return NULL;
    }
    obj->programs = kept;
    nv_ctrl_err_t err = nv_ctrl_init(&obj->ctrl, &p, joints, consts, programs,
                                     (uint8_t)n_terminals);
    if (err != NV_CTRL_OK) {
        char detail[96] = {0};
        if (err == NV_CTRL_ERR_PROGRAM) {
            for (Py_ssize_t i = 0; i < n; i++) {
                if (programs[i].code == NULL) continue;
                nv_vm_info_t info;
                nv_vm_err_t verr = nv_vm_verify(programs[i].code, programs[i].len,
                                                (uint8_t)n_terminals, &info);
                if (verr != NV_VM_OK) {
                    PyOS_snprintf(detail, sizeof detail, "programs[%d]: %s at byte %u", (int)i,
                                  nv_vm_strerror(verr), (unsigned)info.error_offset);
                    break;
                }
            }
        }
        Py_DECREF(obj);
        return raise_ctrl_error(err, detail[0] ? detail : NULL);
    }
    return (PyObject *)obj;
}

static void controller_dealloc(ControllerObject *self)
{
    Py_XDECREF(self->programs);
    PyObject_Free(self);
}

/* ---- methods ----------------------------------------------------------------------------- */

static int read_terminals(ControllerObject *self, PyObject *obj, q16_t *terms)
{
    uint8_t nt = self->ctrl.n_terminals;
    if (obj == NULL || obj == Py_None) {
        memset(terms, 0, sizeof(q16_t) * NV_MAX_TERMINALS);
        return 0;
    }
    return read_q16_vector(obj, terms, nt, "terminals");
}

static PyObject *ctl_tick(ControllerObject *self, PyObject *args)
{
    PyObject *t_o = Py_None;
    if (!PyArg_ParseTuple(args, "|O", &t_o)) return NULL;
    q16_t terms[NV_MAX_TERMINALS + 1];
    if (read_terminals(self, t_o, terms) < 0) return NULL;
    q16_t targets[NV_MAX_JOINTS];
    nv_ctrl_tick(&self->ctrl, terms, targets);
    return int32_array_from(targets, self->ctrl.n_joints);
}

static PyObject *ctl_run(ControllerObject *self, PyObject *args, PyObject *kw)
{
    static char *kwlist[] = {"n_ticks", "terminals", "record", NULL};
    Py_ssize_t n_ticks;
    PyObject *t_o = Py_None;
    int record = 1;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "n|Op", kwlist, &n_ticks, &t_o, &record))
        return NULL;
    if (n_ticks < 0) {
        PyErr_SetString(PyExc_ValueError, "n_ticks must be >= 0");
        return NULL;
    }
    q16_t terms[NV_MAX_TERMINALS + 1];
    if (read_terminals(self, t_o, terms) < 0) return NULL;
    nv_ctrl_t *c = &self->ctrl;
    const Py_ssize_t n = c->cpg.n, nj = c->n_joints;
    q16_t targets[NV_MAX_JOINTS];
    if (!record) {
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t k = 0; k < n_ticks; k++) nv_ctrl_tick(c, terms, targets);
        Py_END_ALLOW_THREADS
        Py_RETURN_NONE;
    }
    PyObject *xs = new_int32_array(n_ticks, n), *vs = new_int32_array(n_ticks, n),
             *ts = new_int32_array(n_ticks, nj);
    Py_buffer bx, bv, bt;
    int have = 0;
    if (xs == NULL || vs == NULL || ts == NULL) goto fail;
    if (PyObject_GetBuffer(xs, &bx, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) goto fail;
    have = 1;
    if (PyObject_GetBuffer(vs, &bv, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) goto fail;
    have = 2;
    if (PyObject_GetBuffer(ts, &bt, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) goto fail;
    have = 3;
    q16_t *px = bx.buf, *pv = bv.buf, *pt = bt.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < n_ticks; k++) {
        nv_ctrl_tick(c, terms, pt + k * nj);
        memcpy(px + k * n, c->cpg.x, (size_t)n * sizeof(q16_t));
        memcpy(pv + k * n, c->cpg.v, (size_t)n * sizeof(q16_t));
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&bx);
    PyBuffer_Release(&bv);
    PyBuffer_Release(&bt);
    return Py_BuildValue("(NNN)", xs, vs, ts);
fail:
    if (have >= 1) PyBuffer_Release(&bx);
    if (have >= 2) PyBuffer_Release(&bv);
    if (have >= 3) PyBuffer_Release(&bt);
    Py_XDECREF(xs);
    Py_XDECREF(vs);
    Py_XDECREF(ts);
    return NULL;
}

static PyObject *ctl_reset(ControllerObject *self, PyObject *unused)
{
    (void)unused;
    nv_ctrl_reset(&self->ctrl);
    Py_RETURN_NONE;
}

static PyObject *ctl_state(ControllerObject *self, PyObject *unused)
{
    (void)unused;
    PyObject *x = int32_array_from(self->ctrl.cpg.x, self->ctrl.cpg.n);
    if (x == NULL) return NULL;
    PyObject *v = int32_array_from(self->ctrl.cpg.v, self->ctrl.cpg.n);
    if (v == NULL) {
        Py_DECREF(x);
        return NULL;
    }
    return Py_BuildValue("(NN)", x, v);
}

static PyObject *ctl_unit_outputs(ControllerObject *self, PyObject *unused)
{
    (void)unused;
    q16_t out[NV_MAX_JOINTS];
    for (uint8_t j = 0; j < self->ctrl.n_joints; j++) out[j] = nv_ctrl_unit_output(&self->ctrl, j);
    return int32_array_from(out, self->ctrl.n_joints);
}

static PyObject *ctl_feeds(ControllerObject *self, PyObject *unused)
{
    (void)unused;
    return int32_array_from(self->ctrl.feed, self->ctrl.cpg.n);
}

static PyObject *ctl_coefficients(ControllerObject *self, PyObject *unused)
{
    (void)unused;
    PyObject *a = int32_array_from(self->ctrl.cpg.h_over_tau, self->ctrl.cpg.n);
    if (a == NULL) return NULL;
    PyObject *b = int32_array_from(self->ctrl.cpg.h_over_T, self->ctrl.cpg.n);
    if (b == NULL) {
        Py_DECREF(a);
        return NULL;
    }
    return Py_BuildValue("(NN)", a, b);
}

static PyObject *ctl_get_n_neurons(ControllerObject *self, void *closure)
{
    (void)closure;
    return PyLong_FromLong(self->ctrl.cpg.n);
}

static PyObject *ctl_get_n_joints(ControllerObject *self, void *closure)
{
    (void)closure;
    return PyLong_FromLong(self->ctrl.n_joints);
}

static PyObject *ctl_get_n_terminals(ControllerObject *self, void *closure)
{
    (void)closure;
    return PyLong_FromLong(self->ctrl.n_terminals);
}

static PyMethodDef controller_methods[] = {
    {"tick", (PyCFunction)ctl_tick, METH_VARARGS,
     "tick(terminals=None) -> int32 array (n_joints,): one nv_ctrl_tick; targets in Q16 rad. "
     "terminals: n_terminals Q16 ints (None: all 0)."},
    {"run", (PyCFunction)(void (*)(void))ctl_run, METH_VARARGS | METH_KEYWORDS,
     "run(n_ticks, terminals=None, record=True) -> (x, v, targets): n_ticks ticks in C with the "
     "same terminals; x, v int32 (n_ticks, n_neurons) after each tick, targets (n_ticks, "
     "n_joints). record=False runs the ticks and returns None (for timing)."},
    {"reset", (PyCFunction)ctl_reset, METH_NOARGS, "reset(): nv_ctrl_reset (x[2j] = 0.1, rest 0)."},
    {"state", (PyCFunction)ctl_state, METH_NOARGS,
     "state() -> (x, v): int32 arrays (n_neurons,), Q16."},
    {"unit_outputs", (PyCFunction)ctl_unit_outputs, METH_NOARGS,
     "unit_outputs() -> int32 array (n_joints,): y[2j] - y[2j+1], Q16."},
    {"feeds", (PyCFunction)ctl_feeds, METH_NOARGS,
     "feeds() -> int32 array (n_neurons,): the feed_i() values of the last tick, Q16."},
    {"coefficients", (PyCFunction)ctl_coefficients, METH_NOARGS,
     "coefficients() -> (h_over_tau, h_over_T): int32 arrays (n_neurons,), Q2.30."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef controller_getset[] = {
    {"n_neurons", (getter)ctl_get_n_neurons, NULL, "neurons in the network", NULL},
    {"n_joints", (getter)ctl_get_n_joints, NULL, "joints (oscillator units)", NULL},
    {"n_terminals", (getter)ctl_get_n_terminals, NULL, "terminals a tick reads", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject ControllerType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "nervo._nvcore.Controller",
    .tp_basicsize = sizeof(ControllerObject),
    .tp_dealloc = (destructor)controller_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A controller (nv_ctrl_t): Matsuoka network, feed programs, joint map. Build it "
              "with _nvcore.Controller(...) or nervo.host.gait.cpg.make_controller(...).",
    .tp_methods = controller_methods,
    .tp_getset = controller_getset,
};

static PyObject *py_controller_type(PyObject *self, PyObject *unused)
{
    (void)self;
    (void)unused;
    if (PyType_Ready(&ControllerType) < 0) return NULL;
    Py_INCREF(&ControllerType);
    return (PyObject *)&ControllerType;
}

static PyObject *py_joint_target_rad(PyObject *self, PyObject *args)
{
    (void)self;
    long long lo, hi, gain, signal;
    if (!PyArg_ParseTuple(args, "LLLL", &lo, &hi, &gain, &signal)) return NULL;
    if (lo < NV_Q16_MIN || lo > NV_Q16_MAX || hi < NV_Q16_MIN || hi > NV_Q16_MAX ||
        gain < NV_Q16_MIN || gain > NV_Q16_MAX || signal < NV_Q16_MIN || signal > NV_Q16_MAX) {
        PyErr_SetString(PyExc_ValueError, "joint_target_rad takes Q16.16 ints in [-(2^31-1), 2^31-1]");
        return NULL;
    }
    if (lo >= hi) return raise_ctrl_error(NV_CTRL_ERR_JOINT, NULL);
    nv_joint_map_t j = {(q16_t)lo, (q16_t)hi, (q16_t)gain};
    return PyLong_FromLong((long)nv_joint_target_rad(&j, (q16_t)signal));
}


/* tick_batch(controllers, terminals=None) -> targets (k, n_joints): one tick of each of k
 * controllers (one per simulation of a batch) in one call, the GIL released around the loop. */
static PyObject *py_tick_batch(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *ctl_o, *t_o = Py_None;
    if (!PyArg_ParseTuple(args, "O|O", &ctl_o, &t_o)) return NULL;
    if (PyType_Ready(&ControllerType) < 0) return NULL;
    PyObject *seq = PySequence_Fast(ctl_o, "controllers must be a sequence of Controller");
    if (seq == NULL) return NULL;
    const Py_ssize_t k = PySequence_Fast_GET_SIZE(seq);
    PyObject *out = NULL;
    nv_ctrl_t **ctrls = NULL;
    Py_buffer tb = {0}, ob = {0};
    int have_t = 0, have_o = 0;
    if (k == 0) {
        PyErr_SetString(PyExc_ValueError, "tick_batch needs at least one controller");
        goto done;
    }
    ctrls = PyMem_Malloc((size_t)k * sizeof *ctrls);
    if (ctrls == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    uint8_t nj = 0, nt = 0;
    for (Py_ssize_t i = 0; i < k; i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(seq, i);
        if (!PyObject_TypeCheck(item, &ControllerType)) {
            PyErr_Format(PyExc_TypeError, "controllers[%zd] is not a Controller", i);
            goto done;
        }
        ctrls[i] = &((ControllerObject *)item)->ctrl;
        if (i == 0) {
            nj = ctrls[0]->n_joints;
            nt = ctrls[0]->n_terminals;
        } else if (ctrls[i]->n_joints != nj || ctrls[i]->n_terminals != nt) {
            PyErr_Format(PyExc_ValueError, "controllers[%zd] has %u joints and %u terminals, "
                         "controllers[0] %u and %u: a batch must share both", i,
                         ctrls[i]->n_joints, ctrls[i]->n_terminals, nj, nt);
            goto done;
        }
    }
    const q16_t *terms = NULL;
    static const q16_t zeros[NV_MAX_TERMINALS + 1];
    if (t_o != Py_None) {
        if (PyObject_GetBuffer(t_o, &tb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) goto done;
        have_t = 1;
        const char *f = tb.format ? tb.format : "B";
        if (*f == '<' || *f == '=' || *f == '@') f++;
        if (tb.itemsize != 4 || (strcmp(f, "i") != 0 && strcmp(f, "l") != 0) ||
            tb.len != (Py_ssize_t)(4 * k * nt)) {
            PyErr_Format(PyExc_ValueError, "terminals must be int32 of shape (%zd, %u)", k, nt);
            goto done;
        }
        terms = tb.buf;
    }
    out = new_int32_array(k, nj);
    if (out == NULL) goto done;
    if (PyObject_GetBuffer(out, &ob, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        Py_CLEAR(out);
        goto done;
    }
    have_o = 1;
    q16_t *targets = ob.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < k; i++)
        nv_ctrl_tick(ctrls[i], terms != NULL ? terms + i * nt : zeros, targets + i * nj);
    Py_END_ALLOW_THREADS
done:
    if (have_o) PyBuffer_Release(&ob);
    if (have_t) PyBuffer_Release(&tb);
    PyMem_Free(ctrls);
    Py_DECREF(seq);
    return out;
}

PyMethodDef nv_bind_cpg_methods[] = {
    {"Controller", (PyCFunction)(void (*)(void))py_controller, METH_VARARGS | METH_KEYWORDS,
     "Controller(step_us, tau_s, T_s, w, b, u0, lo_rad, hi_rad, gain, consts=None, "
     "programs=None, n_terminals=0) -> Controller. All values Q16.16 ints: tau_s, T_s (n,), "
     "w (n, n) or flat row-major, b, u0, lo_rad/hi_rad/gain (n/2,), consts (4,); programs: n "
     "items of bytes (VM bytecode) or None (feed 0). ValueError(.code = nv_ctrl_err) if "
     "nv_ctrl_init refuses."},
    {"tick_batch", py_tick_batch, METH_VARARGS,
     "tick_batch(controllers, terminals=None) -> int32 array (k, n_joints): one tick of each "
     "of k controllers sharing n_joints and n_terminals; terminals int32 (k, n_terminals)."},
    {"controller_type", py_controller_type, METH_NOARGS,
     "controller_type() -> type: the type of the objects Controller(...) returns."},
    {"joint_target_rad", py_joint_target_rad, METH_VARARGS,
     "joint_target_rad(lo, hi, gain, signal) -> int: nv_joint_target_rad, all Q16.16 "
     "(docs/joint_map.md)."},
    {NULL, NULL, 0, NULL},
};
