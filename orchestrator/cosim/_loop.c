/* The stepping loop of ``algorithm.Stepper`` in compiled code, for the schedules it can
 * take (``compiled_loop.py`` decides and builds it): FMU instances exchanging Real ports
 * through their fmi2SetReal / fmi2DoStep / fmi2GetReal, without jitter. It makes the
 * calls the Python loop makes, in the same order and with the same values, bit for bit
 * (tests/test_compiled_loop.py): the same tick arithmetic, the same lazy sets (skipped when
 * the values equal the last ones set and none is zero, or, for one contiguous slice, when
 * it is the same publication), the same fetch masks (``reads.ReadPlan``), the same record
 * rows.
 *
 * A producer's fetched publications are kept in a ring (``Ring``); every reader (an input
 * group of a consumer, or the recorder) holds a ``Cursor`` on it: the publication it read
 * last, stamped by the end of the producer's step or, on a Gauss-Seidel connection that
 * runs with the order, by its start. Record rows go to the sink as they are made (from here,
 * as the Python loop hands them over; an exception it raises, a divergence, stops the loop
 * there), or, given a run's arrays (``loop_record_into``), are written there, the sink
 * called only for a row that diverges or finds the room full. ``loop_run`` steps until its budget of macro steps or time is spent, a signal
 * handler raises (checked every macro step), an FMI call returns Error or worse, an interrupt is pending (pythonfmu's guard holds it
 * in a list), or a node has events due (the Python side applies them with fmi2SetXxx by
 * name, ``loop_events_applied``, and the loop goes on from that node); ``loop_state`` gives
 * the state for the Python side to take over.
 *
 * The layout of ``spec`` (int64) is written by ``compiled_loop.build`` and read here in
 * the same order; see there.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

typedef int (*fmi_set_real)(void *, const unsigned int *, size_t, const double *);
typedef int (*fmi_do_step)(void *, double, double, int);
typedef int (*fmi_get_real)(void *, const unsigned int *, size_t, double *);

enum { DONE = 0, BUDGET = 1, FAILED = 2, INTERRUPTED = 3, OVERFLOW = 4, EVENT = 5, REQUESTED = 6 };
enum { CALL_SET = 0, CALL_STEP = 1, CALL_GET = 2 };

typedef struct {
    int n_out;
    int64_t mask;                  /* capacity - 1, the capacity a power of two */
    int64_t newest;                /* sequence number of the newest publication */
    int64_t *stamp_end, *stamp_start;
    double *values;                /* capacity x n_out */
} Ring;

typedef struct {
    int ring, use_start;
    int64_t delay, head;           /* head: the publication read last */
} Cursor;

typedef struct {
    int cursor, n_picks;
    int64_t *picks;                /* (input position, output position) pairs */
} Group;

/* What decides a node's fetch flags (``reads.ReadPlan.needed``, which this computes the
 * same, block by block): its schedule, its readers' schedules and delays, the record ticks
 * when it is recorded. Ticks; ``total`` its steps in the run. */
typedef struct {
    int64_t step, offset, total, stop;
    int n_readers;
    int64_t *readers;              /* (step, offset, delay, use_start) per reader */
    const int64_t *rec;            /* sorted record ticks (none: not recorded) */
    Py_ssize_t n_rec;
    Py_buffer rec_view;
} MaskPlan;

static void mask_plan_free(MaskPlan *m);

typedef struct {
    void *comp;
    fmi_set_real set_real;
    fmi_do_step do_step;
    fmi_get_real get_real;
    int n_in, n_out, n_groups;
    unsigned int *vr_in, *vr_out;
    int64_t step, offset;
    double h;
    Group *groups;
    int contiguous, c_cursor;      /* one group, a slice [c_a, c_b) of the producer's outputs */
    int64_t c_a, c_b;
    const unsigned char *fetch;    /* one flag per step from fetch_base; NULL: fetch after every step */
    Py_ssize_t n_fetch;
    int64_t fetch_base;            /* the step of fetch[0] */
    MaskPlan *plan;                /* the flags made here, a block at a time (NULL: fetch every step) */
    unsigned char *block;
    const int64_t *ev_ticks;       /* the ticks of its events, sorted (applied by the Python side) */
    int64_t n_ev, ev_pos;
    int release_gil;               /* not a pythonfmu FMU: its calls are made without the interpreter lock */
    /* state */
    int64_t nxt, steps, last_head;
    int has_last_set;
    double last_time;              /* s: the time of its last fmi2DoStep, NAN before */
    double *applied, *last_set, *values;
    int64_t *source, *last_source; /* per input: the publication and output it came from (see differs) */
} Node;

typedef struct {
    int cursor, node;              /* cursor >= 0: outputs from it; else node's applied inputs */
    int n_picks;
    int64_t *picks;                /* (slot, position) pairs */
} RecEntry;

typedef struct {
    int n_nodes, n_cursors, n_rec, n_record, lazy;
    int64_t stop, tps, n_ticks;
    PyObject *sink;                /* sink(tick, values) for the record rows (see record), or None */
    PyObject *requests;            /* the module whose ``requested`` is a stop request (cosim.interrupts) */
    PyObject *requested_name;
    Ring *rings;                   /* one per node (its own publications) */
    Cursor *cursors;
    Node *nodes;
    int *order;
    RecEntry *rec;
    const int64_t *record_ticks;
    /* state */
    int64_t t, last_macro, rec_pos, count;
    int resume, event_node;        /* resume: the position in the order to go on from in tick t */
    int64_t raised_at;             /* the tick the Python loop would stop at, after an exception */
    int failed_node, failed_call, failed_status;
    /* the record rows written here (loop_record_into), else NULL: every row to the sink */
    double *rec_data, *scratch;    /* rec_cap rows of n_record values; one row, for the sink */
    int64_t *rec_ticks, *rec_count, rec_cap;
    int has_bound;
    double bound;                  /* |value| above it diverges (the scenario's max_abs) */
    Py_buffer rec_data_view, rec_ticks_view, rec_count_view;
    PyObject *owned;               /* the spec, masks, ticks and pending list, kept alive */
    PyObject *pending;             /* [bool]: an interrupt held by pythonfmu's guard */
    Py_buffer spec_view, ticks_view, initial_view;
    int64_t *mem_i;
    double *mem_d;
} Loop;

static const char *CAPSULE = "pipo_cosim.loop";

static void release_view(Py_buffer *view)
{
    if (view->obj) {
        PyBuffer_Release(view);
        view->obj = NULL;
    }
}

static void loop_free(PyObject *capsule)
{
    Loop *L = PyCapsule_GetPointer(capsule, CAPSULE);
    if (L == NULL)
        return;
    if (L->rings) {
        for (int i = 0; i < L->n_nodes; i++) {
            PyMem_Free(L->rings[i].stamp_end);
            PyMem_Free(L->rings[i].stamp_start);
            PyMem_Free(L->rings[i].values);
        }
    }
    if (L->nodes) {
        for (int i = 0; i < L->n_nodes; i++) {
            PyMem_Free(L->nodes[i].groups);
            PyMem_Free(L->nodes[i].applied);
            PyMem_Free(L->nodes[i].last_set);
            PyMem_Free(L->nodes[i].values);
            PyMem_Free(L->nodes[i].vr_in);
            PyMem_Free(L->nodes[i].vr_out);
            PyMem_Free(L->nodes[i].source);
            PyMem_Free(L->nodes[i].last_source);
            mask_plan_free(L->nodes[i].plan);
            PyMem_Free(L->nodes[i].block);
        }
    }
    PyMem_Free(L->rings);
    PyMem_Free(L->cursors);
    PyMem_Free(L->nodes);
    PyMem_Free(L->order);
    PyMem_Free(L->rec);
    PyMem_Free(L->scratch);
    release_view(&L->rec_data_view);
    release_view(&L->rec_ticks_view);
    release_view(&L->rec_count_view);
    if (L->spec_view.obj)
        PyBuffer_Release(&L->spec_view);
    if (L->ticks_view.obj)
        PyBuffer_Release(&L->ticks_view);
    if (L->initial_view.obj)
        PyBuffer_Release(&L->initial_view);
    Py_XDECREF(L->owned);
    Py_XDECREF(L->pending);
    Py_XDECREF(L->requests);
    Py_XDECREF(L->requested_name);
    PyMem_Free(L);
}

/* Reading the spec: a position in it and its end. */
typedef struct {
    const int64_t *p, *end;
    int bad;
} Reader;

static int64_t next_int(Reader *r)
{
    if (r->p >= r->end) {
        r->bad = 1;
        return 0;
    }
    return *r->p++;
}

static void *zalloc(size_t n)
{
    void *p = PyMem_Calloc(n ? n : 1, 1);
    return p;
}

/* A C-contiguous buffer of 8-byte items of the format given ("q" int64, "d" float64),
 * writable if ``flags`` has PyBUF_WRITABLE. */
static int get_buffer_flags(PyObject *obj, Py_buffer *view, const char *format, int flags, const char *who)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | flags) < 0)
        return -1;
    const char *f = view->format ? view->format : "B";
    if (*f == '<' || *f == '=' || *f == '@')
        f++;
    if (view->itemsize != 8 || (strcmp(f, format) != 0 && !(format[0] == 'q' && strcmp(f, "l") == 0))) {
        release_view(view);
        PyErr_Format(PyExc_TypeError, "%s: a buffer of %s expected", who, format[0] == 'd' ? "float64" : "int64");
        return -1;
    }
    return 0;
}

static int get_buffer(PyObject *obj, Py_buffer *view, const char *format)
{
    return get_buffer_flags(obj, view, format, 0, "loop_new");
}

/* ---- fetch flags made here (reads.ReadPlan.needed, the same flags) ---- */
#define MASK_BLOCK 32768           /* steps per block, as reads.BLOCK */
static const int64_t MAX_TICK = (int64_t)1 << 62;

static inline int64_t ceil_div(int64_t x, int64_t d)      /* x >= 0, d > 0 */
{
    return x / d + (x % d != 0);
}

static void mask_plan_free(MaskPlan *m)
{
    if (m == NULL)
        return;
    release_view(&m->rec_view);
    PyMem_Free(m->readers);
    PyMem_Free(m);
}

/* plan: int64 buffer (step, offset, total, stop, n_readers, then (step, offset, delay,
 * use_start) per reader), rec: int64 buffer of sorted record ticks (empty: not recorded).
 * NULL with an exception set when malformed. */
static MaskPlan *mask_plan_new(PyObject *plan, PyObject *rec, const char *who)
{
    Py_buffer view = {0};
    if (get_buffer_flags(plan, &view, "q", 0, who) < 0)
        return NULL;
    const int64_t *v = view.buf;
    Py_ssize_t len = view.len / 8;
    MaskPlan *m = zalloc(sizeof(MaskPlan));
    if (m == NULL) {
        release_view(&view);
        PyErr_NoMemory();
        return NULL;
    }
    /* a plan is made only while twice the longest time is below MAX_TICK (reads.ReadPlan.exact):
     * every sum below stays within int64 then; total: the node's steps (reads.n_points) */
    int ok = len >= 5 && v[0] > 0 && v[1] >= 0 && v[1] < MAX_TICK / 2 && v[3] >= 0 && v[3] < MAX_TICK / 2 &&
             v[4] >= 0 && v[4] < (1 << 20) && len == 5 + 4 * v[4];
    if (ok) {
        int64_t total = v[1] > 0 ? 1 + (v[1] < v[3] ? ceil_div(v[3] - v[1], v[0]) : 0) : ceil_div(v[3], v[0]);
        ok = v[2] == total;
    }
    for (int64_t j = 0; ok && j < v[4]; j++)
        ok = v[5 + 4 * j] > 0 && v[6 + 4 * j] >= 0 && v[6 + 4 * j] < MAX_TICK / 2 && v[7 + 4 * j] >= 0 &&
             v[7 + 4 * j] < MAX_TICK / 2 && (v[8 + 4 * j] == 0 || v[8 + 4 * j] == 1);
    if (ok) {
        m->step = v[0], m->offset = v[1], m->total = v[2], m->stop = v[3], m->n_readers = (int)v[4];
        m->readers = zalloc(sizeof(int64_t) * 4 * (size_t)m->n_readers);
        if (m->readers == NULL) {
            release_view(&view);
            mask_plan_free(m);
            PyErr_NoMemory();
            return NULL;
        }
        memcpy(m->readers, v + 5, sizeof(int64_t) * 4 * (size_t)m->n_readers);
    }
    release_view(&view);
    if (!ok) {
        mask_plan_free(m);
        PyErr_Format(PyExc_ValueError, "%s: a malformed fetch plan", who);
        return NULL;
    }
    if (get_buffer_flags(rec, &m->rec_view, "q", 0, who) < 0) {
        mask_plan_free(m);
        return NULL;
    }
    m->rec = m->rec_view.buf;
    m->n_rec = m->rec_view.len / 8;
    return m;
}

/* The start tick of step k; the stop for k == total, nothing (MAX_TICK) beyond (reads._points). */
static inline int64_t step_start(const MaskPlan *m, int64_t k)
{
    if (k > m->total)
        return MAX_TICK;
    if (k == m->total)
        return m->stop;
    if (m->offset > 0)
        return k == 0 ? 0 : m->offset + (k - 1) * m->step;
    return k * m->step;
}

/* A reader's first communication point at or after tick x >= 0 (reads._first_point_at_or_after). */
static inline int64_t first_point(int64_t step, int64_t offset, int64_t x)
{
    if (x <= 0)
        return 0;
    if (offset > 0)
        return x <= offset ? offset : offset + ceil_div(x - offset, step) * step;
    return ceil_div(x, step) * step;
}

/* The flags of steps k0 .. k1 - 1 (k1 <= total) into out: 1 where a reader reads the
 * publication of that step (a reader's point p < stop with s + d <= p < s' + d; a record
 * tick in [end_k, end_k+1): see reads). */
static void mask_flags(const MaskPlan *m, int64_t k0, int64_t k1, unsigned char *out)
{
    Py_ssize_t r = 0;
    if (m->n_rec) {                        /* the first record tick at or after step k0's end */
        Py_ssize_t lo = 0, hi = m->n_rec;
        int64_t first_end = step_start(m, k0 + 1);
        while (lo < hi) {
            Py_ssize_t mid = lo + (hi - lo) / 2;
            if (m->rec[mid] < first_end)
                lo = mid + 1;
            else
                hi = mid;
        }
        r = lo;
    }
    for (int64_t k = k0; k < k1; k++) {
        int64_t s_start = step_start(m, k), s_end = step_start(m, k + 1), nxt_end = step_start(m, k + 2);
        int64_t nxt_start = k + 1 < m->total ? s_end : MAX_TICK;
        int need = 0;
        for (int j = 0; j < m->n_readers && !need; j++) {
            const int64_t *rd = m->readers + 4 * j;
            int64_t s = rd[3] ? s_start : s_end, s_next = rd[3] ? nxt_start : nxt_end;
            int64_t limit = s_next + rd[2] < m->stop ? s_next + rd[2] : m->stop;
            need = first_point(rd[0], rd[1], s + rd[2]) < limit;
        }
        if (m->n_rec) {
            while (r < m->n_rec && m->rec[r] < s_end)
                r++;
            need |= r < m->n_rec && m->rec[r] < nxt_end;
        }
        out[k - k0] = (unsigned char)need;
    }
}

/* The node's next block of flags, from step k (its fetch pointer, base and length). */
static void fill_block(Node *n, int64_t k)
{
    int64_t k1 = n->plan->total - k > MASK_BLOCK ? k + MASK_BLOCK : n->plan->total;
    mask_flags(n->plan, k, k1, n->block);
    n->fetch = n->block;
    n->fetch_base = k;
    n->n_fetch = (Py_ssize_t)(k1 - k);
}

/* fetch_mask(plan, record_ticks, k0, k1) -> bytes: the flags of steps k0 <= k < k1
 * (clipped at the last step), as the loop makes them (tests/test_reads.py). */
PyObject *fetch_mask(PyObject *self, PyObject *args)
{
    PyObject *plan, *rec;
    long long k0, k1;
    if (!PyArg_ParseTuple(args, "OOLL", &plan, &rec, &k0, &k1))
        return NULL;
    MaskPlan *m = mask_plan_new(plan, rec, "fetch_mask");
    if (m == NULL)
        return NULL;
    if (k1 > m->total)
        k1 = m->total;
    if (k0 < 0)
        k0 = 0;
    PyObject *out = PyBytes_FromStringAndSize(NULL, k1 > k0 ? (Py_ssize_t)(k1 - k0) : 0);
    if (out != NULL && k1 > k0)
        mask_flags(m, k0, k1, (unsigned char *)PyBytes_AS_STRING(out));
    mask_plan_free(m);
    return out;
}

/* loop_new(spec: int64 buffer, initial: float64 buffer (every node's initial outputs, in node
 * order), record_ticks: int64 buffer, masks: tuple (per node: None, fetch after every step, or a
 * fetch plan, (plan, record ticks): see mask_plan_new), pending: list,
 * sink: callable or None, lazy: bool, requests: module, python_fmus: tuple of bools) -> capsule */
PyObject *loop_new(PyObject *self, PyObject *args)
{
    PyObject *spec, *initial, *ticks, *masks, *pending, *sink, *requests, *python_fmus;
    int lazy;
    if (!PyArg_ParseTuple(args, "OOOO!O!OpOO!", &spec, &initial, &ticks, &PyTuple_Type, &masks, &PyList_Type,
                          &pending, &sink, &lazy, &requests, &PyTuple_Type, &python_fmus))
        return NULL;
    Loop *L = zalloc(sizeof(Loop));
    if (L == NULL)
        return PyErr_NoMemory();
    PyObject *capsule = PyCapsule_New(L, CAPSULE, loop_free);
    if (capsule == NULL) {
        PyMem_Free(L);
        return NULL;
    }
    L->owned = Py_BuildValue("(OOOOO)", spec, initial, ticks, masks, sink);
    L->sink = sink;
    L->pending = pending;
    Py_INCREF(pending);
    L->requests = requests;
    Py_INCREF(requests);
    L->requested_name = PyUnicode_InternFromString("requested");
    if (L->owned == NULL || L->requested_name == NULL || get_buffer(spec, &L->spec_view, "q") < 0 ||
        get_buffer(ticks, &L->ticks_view, "q") < 0 || get_buffer(initial, &L->initial_view, "d") < 0) {
        Py_DECREF(capsule);
        return NULL;
    }
    Reader r = {L->spec_view.buf, (const int64_t *)L->spec_view.buf + L->spec_view.len / 8, 0};
    const double *init = L->initial_view.buf;
    Py_ssize_t n_init = L->initial_view.len / 8, used_init = 0;
    L->record_ticks = L->ticks_view.buf;
    L->n_ticks = L->ticks_view.len / 8;
    L->lazy = lazy;
    L->n_nodes = (int)next_int(&r);
    L->n_cursors = (int)next_int(&r);
    L->n_rec = (int)next_int(&r);
    L->n_record = (int)next_int(&r);
    L->stop = next_int(&r);
    L->tps = next_int(&r);
    if (r.bad || L->n_nodes <= 0 || L->n_cursors < 0 || L->n_rec < 0 || L->n_record < 0 || L->tps <= 0 ||
        L->stop < 0 || PyTuple_GET_SIZE(masks) != L->n_nodes || PyTuple_GET_SIZE(python_fmus) != L->n_nodes)
        goto bad;
    L->rings = zalloc(sizeof(Ring) * L->n_nodes);
    L->nodes = zalloc(sizeof(Node) * L->n_nodes);
    L->cursors = zalloc(sizeof(Cursor) * (L->n_cursors ? L->n_cursors : 1));
    L->order = zalloc(sizeof(int) * L->n_nodes);
    L->rec = zalloc(sizeof(RecEntry) * (L->n_rec ? L->n_rec : 1));
    L->scratch = zalloc(sizeof(double) * (L->n_record ? L->n_record : 1));
    if (!L->rings || !L->nodes || !L->cursors || !L->order || !L->rec || !L->scratch)
        goto nomem;
    for (int c = 0; c < L->n_cursors; c++) {
        L->cursors[c].ring = (int)next_int(&r);
        L->cursors[c].use_start = (int)next_int(&r);
        L->cursors[c].delay = next_int(&r);
        L->cursors[c].head = 0;
        if (L->cursors[c].ring < 0 || L->cursors[c].ring >= L->n_nodes)
            goto bad;
    }
    for (int i = 0; i < L->n_nodes; i++) {
        Node *n = &L->nodes[i];
        Ring *g = &L->rings[i];
        n->comp = (void *)(intptr_t)next_int(&r);
        n->set_real = (fmi_set_real)(intptr_t)next_int(&r);
        n->do_step = (fmi_do_step)(intptr_t)next_int(&r);
        n->get_real = (fmi_get_real)(intptr_t)next_int(&r);
        n->n_in = (int)next_int(&r);
        n->n_out = (int)next_int(&r);
        n->step = next_int(&r);
        n->offset = next_int(&r);
        int64_t capacity = next_int(&r);
        n->contiguous = (int)next_int(&r);
        n->c_cursor = (int)next_int(&r);
        n->c_a = next_int(&r);
        n->c_b = next_int(&r);
        n->n_groups = (int)next_int(&r);
        n->n_ev = next_int(&r);
        if (r.bad || n->n_ev < 0 || r.end - r.p < n->n_ev)
            goto bad;
        n->ev_ticks = r.p;
        r.p += n->n_ev;
        if (r.bad || n->n_in < 0 || n->n_out < 0 || n->n_in > (1 << 20) || n->n_out > (1 << 20) || n->step <= 0 ||
            capacity < 2 || (capacity & (capacity - 1)) || n->n_groups < 0 ||
            (uint64_t)capacity > (uint64_t)PY_SSIZE_T_MAX / (sizeof(double) * (size_t)(n->n_out + 2)))
            goto bad;
        n->release_gil = !PyObject_IsTrue(PyTuple_GET_ITEM(python_fmus, i));
        n->h = (double)n->step / (double)L->tps;
        n->vr_in = zalloc(sizeof(unsigned int) * n->n_in);
        n->vr_out = zalloc(sizeof(unsigned int) * n->n_out);
        n->applied = zalloc(sizeof(double) * n->n_in);
        n->last_set = zalloc(sizeof(double) * n->n_in);
        n->values = zalloc(sizeof(double) * n->n_in);
        n->source = zalloc(sizeof(int64_t) * 3 * n->n_in);
        n->last_source = zalloc(sizeof(int64_t) * 3 * n->n_in);
        n->groups = zalloc(sizeof(Group) * n->n_groups);
        g->n_out = n->n_out;
        g->mask = capacity - 1;
        g->stamp_end = zalloc(sizeof(int64_t) * capacity);
        g->stamp_start = zalloc(sizeof(int64_t) * capacity);
        g->values = zalloc(sizeof(double) * capacity * (n->n_out ? n->n_out : 1));
        if (!n->vr_in || !n->vr_out || !n->applied || !n->last_set || !n->values || !n->source || !n->last_source ||
            !n->groups || !g->stamp_end ||
            !g->stamp_start || !g->values)
            goto nomem;
        for (int k = 0; k < n->n_in; k++)
            n->vr_in[k] = (unsigned int)next_int(&r);
        for (int k = 0; k < n->n_out; k++)
            n->vr_out[k] = (unsigned int)next_int(&r);
        for (int k = 0; k < n->n_groups; k++) {
            Group *gr = &n->groups[k];
            gr->cursor = (int)next_int(&r);
            gr->n_picks = (int)next_int(&r);
            if (r.bad || gr->cursor < 0 || gr->cursor >= L->n_cursors || gr->n_picks < 0 ||
                r.end - r.p < 2 * (int64_t)gr->n_picks)
                goto bad;
            gr->picks = (int64_t *)r.p;
            r.p += 2 * gr->n_picks;
            for (int q = 0; q < gr->n_picks; q++)     /* output positions: checked below */
                if (gr->picks[2 * q] < 0 || gr->picks[2 * q] >= n->n_in || gr->picks[2 * q + 1] < 0)
                    goto bad;
        }
        if (n->contiguous && (n->c_cursor < 0 || n->c_cursor >= L->n_cursors || n->c_a < 0 || n->c_b < n->c_a ||
                              n->c_b - n->c_a != n->n_in))
            goto bad;
        /* the initial publication: sequence 0, stamped before any tick */
        if (used_init + n->n_out > n_init)
            goto bad;
        g->stamp_end[0] = g->stamp_start[0] = -((int64_t)1 << 62);
        memcpy(g->values, init + used_init, sizeof(double) * n->n_out);
        used_init += n->n_out;
        g->newest = 0;
        PyObject *m = PyTuple_GET_ITEM(masks, i);
        if (PyTuple_Check(m) && PyTuple_GET_SIZE(m) == 2) {   /* a fetch plan: blocks made as the node steps */
            n->plan = mask_plan_new(PyTuple_GET_ITEM(m, 0), PyTuple_GET_ITEM(m, 1), "loop_new");
            if (n->plan == NULL) {
                Py_DECREF(capsule);
                return NULL;
            }
            if (n->plan->step != n->step || n->plan->offset != n->offset || n->plan->stop != L->stop)
                goto bad;
            n->block = zalloc(MASK_BLOCK);
            if (n->block == NULL)
                goto nomem;
            n->fetch = n->block;
        } else if (m != Py_None) {
            goto bad;
        }
        n->last_time = NAN;
        n->last_head = -1;
    }
    for (int i = 0; i < L->n_nodes; i++) {
        L->order[i] = (int)next_int(&r);
        if (L->order[i] < 0 || L->order[i] >= L->n_nodes)
            goto bad;
    }
    for (int e = 0; e < L->n_rec; e++) {
        RecEntry *x = &L->rec[e];
        x->cursor = (int)next_int(&r);
        x->node = (int)next_int(&r);
        x->n_picks = (int)next_int(&r);
        if (r.bad || x->cursor >= L->n_cursors || x->node < 0 || x->node >= L->n_nodes || x->n_picks < 0 ||
            r.end - r.p < 2 * (int64_t)x->n_picks)
            goto bad;
        x->picks = (int64_t *)r.p;
        r.p += 2 * x->n_picks;
        int width = x->cursor >= 0 ? L->nodes[L->cursors[x->cursor].ring].n_out : L->nodes[x->node].n_in;
        for (int q = 0; q < x->n_picks; q++)
            if (x->picks[2 * q] < 0 || x->picks[2 * q] >= L->n_record || x->picks[2 * q + 1] < 0 ||
                x->picks[2 * q + 1] >= width)
                goto bad;
    }
    for (int i = 0; i < L->n_nodes; i++) {  /* what reads a producer's outputs: checked now */
        Node *n = &L->nodes[i];
        for (int k = 0; k < n->n_groups; k++) {
            Group *gr = &n->groups[k];
            for (int q = 0; q < gr->n_picks; q++)
                if (gr->picks[2 * q + 1] >= L->nodes[L->cursors[gr->cursor].ring].n_out)
                    goto bad;
        }
        if (n->contiguous && n->c_b > L->nodes[L->cursors[n->c_cursor].ring].n_out)
            goto bad;
    }
    if (r.bad || r.p != r.end || used_init != n_init)
        goto bad;
    return capsule;
bad:
    Py_DECREF(capsule);
    PyErr_SetString(PyExc_ValueError, "loop_new: a malformed loop specification");
    return NULL;
nomem:
    Py_DECREF(capsule);
    return PyErr_NoMemory();
}

/* The publication a cursor reads at ``limit``: the newest whose stamp is <= limit. */
static inline int64_t advance(Loop *L, Cursor *c, int64_t limit)
{
    Ring *g = &L->rings[c->ring];
    const int64_t *stamp = c->use_start ? g->stamp_start : g->stamp_end;
    while (c->head < g->newest && stamp[(c->head + 1) & g->mask] <= limit)
        c->head++;
    return c->head;
}

static inline const double *published(Loop *L, int ring, int64_t seq)
{
    Ring *g = &L->rings[ring];
    return g->values + (size_t)(seq & g->mask) * (size_t)(g->n_out ? g->n_out : 1);
}

static inline int interrupt_pending(Loop *L)
{
    return PyList_GET_SIZE(L->pending) > 0 && PyObject_IsTrue(PyList_GET_ITEM(L->pending, 0)) == 1;
}

/* A new publication of node i would overwrite one a cursor still reads. */
static int ring_full(Loop *L, int i)
{
    Ring *g = &L->rings[i];
    int64_t seq = g->newest + 1;
    for (int c = 0; c < L->n_cursors; c++)
        if (L->cursors[c].ring == i && seq - L->cursors[c].head > g->mask)
            return 1;
    return 0;
}

static int fail(Loop *L, int node, int call, int status, int interrupted)
{
    L->failed_node = node;
    L->failed_call = call;
    L->failed_status = status;
    return interrupted ? INTERRUPTED : FAILED;
}

/* A status the Python loop raises for: above Warning, or none FMI defines (below OK). */
static inline int bad_status(int status)
{
    return status > 1 || status < 0;
}

static int call_set(Node *n, const double *values)
{
    if (!n->release_gil)
        return n->set_real(n->comp, n->vr_in, (size_t)n->n_in, values);
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = n->set_real(n->comp, n->vr_in, (size_t)n->n_in, values);
    Py_END_ALLOW_THREADS
    return status;
}

static int call_step(Node *n, double t, double h)
{
    if (!n->release_gil)
        return n->do_step(n->comp, t, h, 1);
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = n->do_step(n->comp, t, h, 1);
    Py_END_ALLOW_THREADS
    return status;
}

static int call_get(Node *n, double *out)
{
    if (!n->release_gil)
        return n->get_real(n->comp, n->vr_out, (size_t)n->n_out, out);
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = n->get_real(n->comp, n->vr_out, (size_t)n->n_out, out);
    Py_END_ALLOW_THREADS
    return status;
}

/* Whether input k differs from what was set last, as the Python loop's ``values !=
 * last_set`` decides: equal values are the same, and a NaN is the same only as itself (the
 * same float object there: the same output of the same publication). */
static inline int differs(const Node *n, int k)
{
    double v = n->values[k], w = n->last_set[k];
    if (v == w)
        return 0;
    if (v == v || w == w)                  /* not both NaN */
        return 1;
    const int64_t *a = n->source + 3 * k, *b = n->last_source + 3 * k;
    return a[0] != b[0] || a[1] != b[1] || a[2] != b[2];
}

/* Node i's inputs at tick t, set when the Python loop would set them. */
static int gather_and_set(Loop *L, int i, Node *n, int64_t t)
{
    double *values = n->values;
    int64_t *source = n->source;
    if (n->contiguous) {
        Cursor *c = &L->cursors[n->c_cursor];
        int64_t head = advance(L, c, t - c->delay);
        if (head == n->last_head && n->has_last_set && L->lazy)
            return 0;                      /* the publication set last time */
        memcpy(values, published(L, c->ring, head) + n->c_a, sizeof(double) * n->n_in);
        for (int k = 0; k < n->n_in; k++) {
            source[3 * k] = c->ring;
            source[3 * k + 1] = head;
            source[3 * k + 2] = n->c_a + k;
        }
        n->last_head = head;
    } else {
        memset(values, 0, sizeof(double) * n->n_in);
        memset(source, 0xff, sizeof(int64_t) * 3 * n->n_in);
        for (int k = 0; k < n->n_groups; k++) {
            Group *gr = &n->groups[k];
            Cursor *c = &L->cursors[gr->cursor];
            int64_t head = advance(L, c, t - c->delay);
            const double *o = published(L, c->ring, head);
            for (int q = 0; q < gr->n_picks; q++) {
                int64_t d = gr->picks[2 * q];
                values[d] = o[gr->picks[2 * q + 1]];
                source[3 * d] = c->ring;
                source[3 * d + 1] = head;
                source[3 * d + 2] = gr->picks[2 * q + 1];
            }
        }
    }
    memcpy(n->applied, values, sizeof(double) * n->n_in);
    int differ = !n->has_last_set || !L->lazy;
    for (int k = 0; k < n->n_in && !differ; k++)   /* equal and non-zero: the same values */
        differ = differs(n, k) || values[k] == 0.0;
    if (!differ)
        return 0;
    int status = call_set(n, values);
    if (interrupt_pending(L))
        return fail(L, i, CALL_SET, status, 1);
    if (bad_status(status))
        return fail(L, i, CALL_SET, status, 0);
    memcpy(n->last_set, values, sizeof(double) * n->n_in);
    memcpy(n->last_source, source, sizeof(int64_t) * 3 * n->n_in);
    n->has_last_set = 1;
    return 0;
}

static int step_node(Loop *L, int i, Node *n, int64_t t)
{
    if (n->ev_pos < n->n_ev && n->ev_ticks[n->ev_pos] <= t) {
        L->event_node = i;                 /* its events first: the Python side applies them */
        return EVENT;
    }
    if (n->n_in) {
        int code = gather_and_set(L, i, n, t);
        if (code)
            return code;
    }
    int64_t t_end;
    double h;
    if (t >= n->offset) {                  /* on the node's grid */
        t_end = t + n->step;
        if (t_end > L->stop) {
            t_end = L->stop;
            h = (double)(t_end - t) / (double)L->tps;
        } else {
            h = n->h;
        }
    } else {
        t_end = n->offset < L->stop ? n->offset : L->stop;
        h = (double)(t_end - t) / (double)L->tps;
    }
    double ts = (double)t / (double)L->tps;
    n->last_time = ts;
    int status = call_step(n, ts, h);
    if (interrupt_pending(L))
        return fail(L, i, CALL_STEP, status, 1);
    if (bad_status(status))
        return fail(L, i, CALL_STEP, status, 0);
    int64_t k = n->steps++;
    if (n->plan != NULL && k - n->fetch_base >= n->n_fetch && k < n->plan->total)
        fill_block(n, k);
    if (n->fetch != NULL && (k - n->fetch_base >= n->n_fetch || !n->fetch[k - n->fetch_base])) {
        n->nxt = t_end;                    /* nobody reads this publication */
        return 0;
    }
    if (ring_full(L, i)) {
        L->failed_node = i;
        return OVERFLOW;
    }
    Ring *g = &L->rings[i];
    int64_t seq = g->newest + 1;
    double *slot = g->values + (size_t)(seq & g->mask) * (size_t)(g->n_out ? g->n_out : 1);
    if (n->n_out) {
        status = call_get(n, slot);
        if (interrupt_pending(L))
            return fail(L, i, CALL_GET, status, 1);
        if (bad_status(status))
            return fail(L, i, CALL_GET, status, 0);
    }
    g->stamp_end[seq & g->mask] = t_end;
    g->stamp_start[seq & g->mask] = t;
    g->newest = seq;
    n->nxt = t_end;
    return 0;
}

/* The recorded values at ``tick`` into ``row`` (n_record values): each entry's outputs
 * from its cursor's publication, or its node's applied inputs. */
static void fill_row(Loop *L, int64_t tick, double *row)
{
    for (int e = 0; e < L->n_rec; e++) {
        RecEntry *x = &L->rec[e];
        const double *src;
        if (x->cursor >= 0) {
            Cursor *c = &L->cursors[x->cursor];
            src = published(L, c->ring, advance(L, c, tick));
        } else {
            src = L->nodes[x->node].applied;
        }
        for (int q = 0; q < x->n_picks; q++)
            row[x->picks[2 * q]] = src[x->picks[2 * q + 1]];
    }
}

/* Whether a row may be kept without the sink: every value finite and within the bound (the
 * sink's own test, cosim/recording.py). */
static int row_ok(const Loop *L, const double *row)
{
    for (int s = 0; s < L->n_record; s++) {
        double v = row[s];
        if (!isfinite(v) || (L->has_bound && fabs(v) > L->bound))
            return 0;
    }
    return 1;
}

/* Row ``row`` to the sink as (tick, [values]); -1 when it raised. */
static int to_sink(Loop *L, int64_t tick, const double *row)
{
    PyObject *values = PyList_New(L->n_record);
    if (values == NULL)
        return -1;
    for (int s = 0; s < L->n_record; s++) {
        PyObject *f = PyFloat_FromDouble(row[s]);
        if (f == NULL) {
            Py_DECREF(values);
            return -1;
        }
        PyList_SET_ITEM(values, s, f);
    }
    PyObject *t = PyLong_FromLongLong((long long)tick);
    PyObject *done = t ? PyObject_CallFunctionObjArgs(L->sink, t, values, NULL) : NULL;
    Py_XDECREF(t);
    Py_DECREF(values);
    if (done == NULL)
        return -1;
    Py_DECREF(done);
    return 0;
}

/* The rows of the record ticks before ``upto``: written into the recording's buffers
 * (loop_record_into) while they are finite and within the bound, else (and without the
 * buffers) handed to the sink, which records the row and raises on it; -1 when it raised
 * (the row it raised on is not counted, as in the Python loop). */
static int record(Loop *L, int64_t upto)
{
    while (L->rec_pos < L->n_ticks && L->record_ticks[L->rec_pos] < upto) {
        int64_t tick = L->record_ticks[L->rec_pos];
        if (L->sink == Py_None) {
            L->rec_pos++;
            continue;
        }
        int64_t n = L->rec_data ? *L->rec_count : 0;
        int direct = L->rec_data != NULL && n >= 0 && n < L->rec_cap;
        double *row = direct ? L->rec_data + n * L->n_record : L->scratch;
        fill_row(L, tick, row);
        if (direct && row_ok(L, row)) {
            L->rec_ticks[n] = tick;
            /* after the row and its tick, as the program is written (a release store: the
             * compiler keeps them before it): another process that maps the buffers
             * (cosim/rows_file.py) finds every row below the count whole, even one that
             * reads them after this process was killed */
            __atomic_store_n(L->rec_count, n + 1, __ATOMIC_RELEASE);
        } else if (to_sink(L, tick, row) < 0) {
            return -1;
        }
        L->rec_pos++;
    }
    return 0;
}

/* loop_record_into(loop, data: float64 buffer of rows x n_record, ticks: int64 buffer of
 * rows, count: int64 buffer of 1, bound: float or None): the loop writes its record rows
 * there, ``count`` the rows written (by the loop and by the sink, which shares them), and
 * calls the sink only for a row that is not finite or exceeds ``bound``, and for every row
 * once ``count`` reaches the room (the sink grows its own arrays). */
PyObject *loop_record_into(PyObject *self, PyObject *args)
{
    PyObject *capsule, *data, *ticks, *count, *bound;
    if (!PyArg_ParseTuple(args, "OOOOO", &capsule, &data, &ticks, &count, &bound))
        return NULL;
    Loop *L = PyCapsule_GetPointer(capsule, CAPSULE);
    if (L == NULL)
        return NULL;
    if (L->rec_data_view.obj) {
        PyErr_SetString(PyExc_ValueError, "loop_record_into: the loop has its buffers already");
        return NULL;
    }
    double b = 0.0;
    if (bound != Py_None && ((b = PyFloat_AsDouble(bound)) == -1.0 && PyErr_Occurred()))
        return NULL;
    if (get_buffer_flags(data, &L->rec_data_view, "d", PyBUF_WRITABLE, "loop_record_into") < 0)
        return NULL;
    if (get_buffer_flags(ticks, &L->rec_ticks_view, "q", PyBUF_WRITABLE, "loop_record_into") < 0 ||
        get_buffer_flags(count, &L->rec_count_view, "q", PyBUF_WRITABLE, "loop_record_into") < 0)
        goto fail;
    Py_ssize_t rows = L->rec_ticks_view.len / 8;
    if (L->rec_count_view.len != 8 || L->rec_data_view.len / 8 != rows * (Py_ssize_t)L->n_record) {
        PyErr_SetString(PyExc_ValueError, "loop_record_into: the buffers do not match (rows x values, rows, 1)");
        goto fail;
    }
    L->rec_data = L->rec_data_view.buf;
    L->rec_ticks = L->rec_ticks_view.buf;
    L->rec_count = L->rec_count_view.buf;
    L->rec_cap = rows;
    L->has_bound = bound != Py_None;
    L->bound = b;
    Py_RETURN_NONE;
fail:
    release_view(&L->rec_data_view);
    release_view(&L->rec_ticks_view);
    release_view(&L->rec_count_view);
    return NULL;
}

static double seconds_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* loop_run(loop, max_macro, max_seconds) -> (code, macro steps so far, tick): step until done
 * (code 0), the budget is spent (1), a call failed (2), an interrupt is pending (3), a ring
 * would overflow (4), a node has events due (5) or a stop was requested (6, between steps). An exception from the sink or a signal
 * handler propagates (``raised_at`` in loop_state: the tick to stop at). */
PyObject *loop_run(PyObject *self, PyObject *args)
{
    PyObject *capsule;
    long long max_macro;
    double max_seconds;
    if (!PyArg_ParseTuple(args, "OLd", &capsule, &max_macro, &max_seconds))
        return NULL;
    Loop *L = PyCapsule_GetPointer(capsule, CAPSULE);
    if (L == NULL)
        return NULL;
    int code = BUDGET;
    long long macro = 0;
    double until = seconds_now() + max_seconds;
    L->raised_at = -1;
    while (1) {
        if (L->t >= L->stop) {
            code = DONE;
            break;
        }
        if (macro >= max_macro || ((macro & 15) == 15 && seconds_now() > until))
            break;
        if (L->resume == 0) {              /* between steps: signal handlers, then a stop request */
            if (PyErr_CheckSignals() < 0) {
                L->raised_at = L->t;
                return NULL;
            }
            PyObject *flag = PyObject_GetAttr(L->requests, L->requested_name);
            int requested = flag ? PyObject_IsTrue(flag) : -1;
            Py_XDECREF(flag);
            if (requested < 0) {
                L->raised_at = L->t;
                return NULL;
            }
            if (requested) {
                code = REQUESTED;
                break;
            }
        }
        int64_t t = L->t, t_new = INT64_MAX;
        int stopped = 0, r = L->resume;
        for (; r < L->n_nodes; r++) {
            int i = L->order[r];
            Node *n = &L->nodes[i];
            if (n->nxt != t)
                continue;
            stopped = step_node(L, i, n, t);
            if (stopped)
                break;
        }
        if (stopped) {
            L->last_macro = t;
            L->resume = stopped == EVENT ? r : 0;
            code = stopped;
            break;
        }
        L->resume = 0;
        for (int i = 0; i < L->n_nodes; i++)
            if (L->nodes[i].nxt < t_new)
                t_new = L->nodes[i].nxt;
        L->last_macro = t;
        L->t = t_new;
        L->count++;
        macro++;
        if (record(L, t_new) < 0) {
            L->raised_at = t;
            return NULL;
        }
    }
    return Py_BuildValue("(iLL)", code, (long long)L->count, (long long)L->t);
}

/* loop_event(loop) -> (node, its first event not applied, the time of its last step in s or
 * NAN): where loop_run stopped with code 5. */
PyObject *loop_event(PyObject *self, PyObject *capsule)
{
    Loop *L = PyCapsule_GetPointer(capsule, CAPSULE);
    if (L == NULL)
        return NULL;
    Node *n = &L->nodes[L->event_node];
    return Py_BuildValue("(iLd)", L->event_node, (long long)n->ev_pos, n->last_time);
}

/* loop_events_applied(loop, node, position): the Python side applied node's events up to
 * ``position``; its inputs are set again at its step (as after any event). */
PyObject *loop_events_applied(PyObject *self, PyObject *args)
{
    PyObject *capsule;
    int i;
    long long position;
    if (!PyArg_ParseTuple(args, "OiL", &capsule, &i, &position))
        return NULL;
    Loop *L = PyCapsule_GetPointer(capsule, CAPSULE);
    if (L == NULL)
        return NULL;
    if (i < 0 || i >= L->n_nodes || position < L->nodes[i].ev_pos || position > L->nodes[i].n_ev) {
        PyErr_SetString(PyExc_ValueError, "loop_events_applied: no such node or event");
        return NULL;
    }
    L->nodes[i].ev_pos = position;
    L->nodes[i].has_last_set = 0;
    Py_RETURN_NONE;
}

/* loop_state(loop) -> dict: what the Python side needs to take over (see compiled_loop). */
PyObject *loop_state(PyObject *self, PyObject *capsule)
{
    Loop *L = PyCapsule_GetPointer(capsule, CAPSULE);
    if (L == NULL)
        return NULL;
    PyObject *nodes = PyList_New(L->n_nodes), *cursors = PyList_New(L->n_cursors);
    if (nodes == NULL || cursors == NULL)
        goto error;
    for (int i = 0; i < L->n_nodes; i++) {
        Node *n = &L->nodes[i];
        PyObject *applied = PyList_New(n->n_in);
        if (applied == NULL)
            goto error;
        for (int k = 0; k < n->n_in; k++)
            PyList_SET_ITEM(applied, k, PyFloat_FromDouble(n->applied[k]));
        PyObject *item = Py_BuildValue("{sLsLsdsN}", "nxt", (long long)n->nxt, "steps", (long long)n->steps,
                                       "last_time", n->last_time, "applied", applied);
        if (item == NULL)
            goto error;
        PyList_SET_ITEM(nodes, i, item);
    }
    for (int c = 0; c < L->n_cursors; c++) {   /* each cursor's queue: its head and what follows */
        Cursor *cu = &L->cursors[c];
        Ring *g = &L->rings[cu->ring];
        PyObject *queue = PyList_New(0);
        if (queue == NULL)
            goto error;
        PyList_SET_ITEM(cursors, c, queue);
        for (int64_t seq = cu->head; seq <= g->newest; seq++) {
            const double *o = published(L, cu->ring, seq);
            PyObject *values = PyList_New(g->n_out);
            if (values == NULL)
                goto error;
            for (int k = 0; k < g->n_out; k++)
                PyList_SET_ITEM(values, k, PyFloat_FromDouble(o[k]));
            int64_t stamp = cu->use_start ? g->stamp_start[seq & g->mask] : g->stamp_end[seq & g->mask];
            PyObject *entry = Py_BuildValue("(LLN)", (long long)seq, (long long)stamp, values);
            if (entry == NULL || PyList_Append(queue, entry) < 0) {
                Py_XDECREF(entry);
                goto error;
            }
            Py_DECREF(entry);
        }
    }
    return Py_BuildValue("{sLsLsLsLsLsisisisNsN}", "t", (long long)L->t, "last_macro", (long long)L->last_macro,
                         "raised_at", (long long)L->raised_at, "rec_pos", (long long)L->rec_pos, "count",
                         (long long)L->count, "failed_node",
                         L->failed_node, "failed_call", L->failed_call, "failed_status", L->failed_status, "nodes",
                         nodes, "cursors", cursors);
error:
    Py_XDECREF(nodes);
    Py_XDECREF(cursors);
    return NULL;
}

/* replay_calls(spec, ops, values) -> calls made: the per-step calls of a traced run, made
 * from compiled code with nothing else (the benchmark's compiled same-calls floor). spec
 * (int64): n_nodes, then per node component, fmi2SetReal, fmi2DoStep, fmi2GetReal, n_in,
 * n_out, the value references in and out; ops (int64): (kind 0 set / 1 step / 2 get, node,
 * index into values) triples; values (float64): the inputs of each set, (t, h) of each step. */
PyObject *replay_calls(PyObject *self, PyObject *args)
{
    Py_buffer spec, ops, values;
    if (!PyArg_ParseTuple(args, "y*y*y*", &spec, &ops, &values))
        return NULL;
    PyObject *result = NULL;
    const int64_t *s = spec.buf, *s_end = s + spec.len / 8;
    const int64_t *o = ops.buf;
    const double *v = values.buf;
    Py_ssize_t n_ops = ops.len / 24, n_values = values.len / 8;
    int n = s < s_end ? (int)*s++ : 0;
    Node *nodes = zalloc(sizeof(Node) * (n > 0 ? n : 1));
    double *scratch = NULL;
    int widest = 1;
    if (nodes == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    for (int i = 0; i < n; i++) {
        if (s_end - s < 6)
            goto bad;
        nodes[i].comp = (void *)(intptr_t)*s++;
        nodes[i].set_real = (fmi_set_real)(intptr_t)*s++;
        nodes[i].do_step = (fmi_do_step)(intptr_t)*s++;
        nodes[i].get_real = (fmi_get_real)(intptr_t)*s++;
        nodes[i].n_in = (int)*s++;
        nodes[i].n_out = (int)*s++;
        if (nodes[i].n_in < 0 || nodes[i].n_out < 0 || nodes[i].n_in > (1 << 20) || nodes[i].n_out > (1 << 20) ||
            s_end - s < (int64_t)nodes[i].n_in + nodes[i].n_out)
            goto bad;
        nodes[i].vr_in = zalloc(sizeof(unsigned int) * nodes[i].n_in);
        nodes[i].vr_out = zalloc(sizeof(unsigned int) * nodes[i].n_out);
        if (!nodes[i].vr_in || !nodes[i].vr_out) {
            PyErr_NoMemory();
            goto done;
        }
        for (int k = 0; k < nodes[i].n_in; k++)
            nodes[i].vr_in[k] = (unsigned int)*s++;
        for (int k = 0; k < nodes[i].n_out; k++)
            nodes[i].vr_out[k] = (unsigned int)*s++;
        if (nodes[i].n_out > widest)
            widest = nodes[i].n_out;
    }
    scratch = zalloc(sizeof(double) * widest);
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t k = 0; k < n_ops; k++) {
        int64_t kind = o[3 * k], i = o[3 * k + 1], at = o[3 * k + 2];
        if (i < 0 || i >= n || at < 0)
            goto bad;
        Node *nd = &nodes[i];
        int status;
        if (kind == CALL_SET) {            /* none for no Real inputs, as FmuInstance makes none */
            if (at > n_values - nd->n_in)
                goto bad;
            status = nd->n_in ? nd->set_real(nd->comp, nd->vr_in, (size_t)nd->n_in, v + at) : 0;
        } else if (kind == CALL_STEP) {
            if (at > n_values - 2)
                goto bad;
            status = nd->do_step(nd->comp, v[at], v[at + 1], 1);
        } else if (kind == CALL_GET) {
            status = nd->n_out ? nd->get_real(nd->comp, nd->vr_out, (size_t)nd->n_out, scratch) : 0;
        } else {
            goto bad;
        }
        if (status > 1 || status < 0) {
            PyErr_Format(PyExc_RuntimeError, "replay_calls: call %zd (kind %d, node %d) returned status %d", k,
                         (int)kind, (int)i, status);
            goto done;
        }
    }
    result = PyLong_FromSsize_t(n_ops);
    goto done;
bad:
    PyErr_SetString(PyExc_ValueError, "replay_calls: a malformed specification");
done:
    if (nodes) {
        for (int i = 0; i < n; i++) {
            PyMem_Free(nodes[i].vr_in);
            PyMem_Free(nodes[i].vr_out);
        }
    }
    PyMem_Free(nodes);
    PyMem_Free(scratch);
    PyBuffer_Release(&spec);
    PyBuffer_Release(&ops);
    PyBuffer_Release(&values);
    return result;
}
