/* Compiled helpers of the master, each with a pure-Python twin it must match exactly
 * (``orchestrator/cosim/native.py`` loads this module when it was built and says so); the
 * stepping loop is in _loop.c.
 *
 * csv_text(rows): a C-contiguous 2-D float64 buffer as CSV rows, every value as Python's
 * "%.17g" % value writes it (17 significant digits, so it reads back bit for bit). Values
 * from 1e-16 up to 2**51 in magnitude take an exact integer path: the value m 2^e times
 * 10^k (k = 16 - its decimal exponent) is m 5^k shifted right by -(e + k) bits, rounded to
 * nearest with ties to even, which is a 17-digit integer. Zeros are written as they are
 * ("0", "-0"). Every other value (inf, NaN, subnormal, very small or large) is formatted
 * by PyOS_double_to_string, the function Python's "%" itself calls.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define MAX_CHARS 32                      /* one formatted value: at most 24 characters */

static const uint64_t TEN16 = 10000000000000000ULL;
static const uint64_t TEN17 = 100000000000000000ULL;

static unsigned __int128 POW5[33];       /* 5^k, k = 0..32 (5^32 < 2^75), filled at import */

static void fill_pow5(void)
{
    POW5[0] = 1;
    for (int k = 1; k <= 32; k++)
        POW5[k] = POW5[k - 1] * 5u;
}

/* m 10^k 2^e (m < 2^53, 0 <= k <= 32) as an integer: its floor, and rounded to nearest
 * with ties to even (``rounded``); 0 when the shift would be to the left (the caller then
 * takes the general path). */
static inline uint64_t scaled(uint64_t m, int e, int k, uint64_t *rounded)
{
    unsigned __int128 p = POW5[k] * m;    /* m 5^k < 2^53 5^32 < 2^128 */
    int s = -(e + k);
    if (s <= 0 || s >= 128)
        return 0;
    unsigned __int128 n = p >> s;
    unsigned __int128 rest = p & ((((unsigned __int128)1) << s) - 1);
    unsigned __int128 half = ((unsigned __int128)1) << (s - 1);
    if (n >> 64)
        return 0;
    *rounded = (uint64_t)n + (rest > half || (rest == half && (n & 1)));
    return (uint64_t)n;
}

/* The 17 significant digits and decimal exponent of a finite |x| in the exact path's
 * range; 0 when x is outside it. */
static inline int digits17(double a, uint64_t *digits, int *exponent)
{
    uint64_t bits;
    memcpy(&bits, &a, sizeof bits);
    int biased = (int)((bits >> 52) & 0x7ff);
    if (biased == 0 || biased == 0x7ff)
        return 0;                         /* zero, subnormal, inf, NaN */
    uint64_t m = (bits & ((1ULL << 52) - 1)) | (1ULL << 52);
    int e = biased - 1075;                /* a = m 2^e */
    if (e >= 0 || a < 1e-16)
        return 0;
    /* floor(log10 2^(biased - 1023)) (78913 / 2^18 is log10 2 to within 2^-24; the shift
     * of a negative product is gcc's and clang's floor): the decimal exponent of a, or one
     * below it, corrected below */
    int x = ((biased - 1023) * 78913) >> 18;
    if (x < -16)                          /* a >= 1e-16: its exponent is -16 or more */
        x = -16;
    for (int tries = 0; tries < 3; tries++) {
        int k = 16 - x;
        uint64_t n, floor_n;
        if (k < 0 || k > 32 || (floor_n = scaled(m, e, k, &n)) == 0)
            return 0;
        if (floor_n < TEN16) {            /* a 10^k below 10^16: x one too large */
            x -= 1;
            continue;
        }
        if (floor_n >= TEN17) {           /* x one too small */
            x += 1;
            continue;
        }
        if (n == TEN17) {                 /* rounded up to the next power of ten */
            n = TEN16;
            x += 1;
        }
        *digits = n;
        *exponent = x;
        return 1;
    }
    return 0;
}

static const char PAIRS[201] =            /* "00" to "99" */
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

/* "%.17g" of the exact path: fixed notation for -4 <= exponent < 17, else d.ddde[+-]XX,
 * trailing zeros of the fraction (and a bare point) removed. Returns the length. */
static inline int format_exact(char *out, int negative, uint64_t n, int x)
{
    char d[17];
    for (int i = 15; i >= 1; i -= 2) {    /* two digits at a time, d[16] d[15] first */
        unsigned r = (unsigned)(n % 100);
        n /= 100;
        d[i] = PAIRS[2 * r];
        d[i + 1] = PAIRS[2 * r + 1];
    }
    d[0] = (char)('0' + n);               /* n < 10^17: one digit left */
    int last = 16;                        /* the last digit kept */
    char *p = out;
    if (negative)
        *p++ = '-';
    if (x >= -4 && x < 17) {
        int point = x + 1;                /* digits before the point (<= 0: leading zeros) */
        if (point < 17) {
            while (last >= point && last > 0 && d[last] == '0')
                last--;
            if (last < point && point > 0)
                last = point - 1;
        }
        if (point <= 0) {
            *p++ = '0';
            *p++ = '.';
            for (int i = 0; i < -point; i++)
                *p++ = '0';
            memcpy(p, d, (size_t)(last + 1));
            p += last + 1;
        } else {
            memcpy(p, d, (size_t)point);
            p += point;
            if (last >= point) {
                *p++ = '.';
                memcpy(p, d + point, (size_t)(last + 1 - point));
                p += last + 1 - point;
            }
        }
    } else {
        while (last > 0 && d[last] == '0')
            last--;
        *p++ = d[0];
        if (last > 0) {
            *p++ = '.';
            memcpy(p, d + 1, (size_t)last);
            p += last;
        }
        *p++ = 'e';
        *p++ = x < 0 ? '-' : '+';
        int ax = x < 0 ? -x : x;
        if (ax >= 100)
            *p++ = (char)('0' + ax / 100);
        *p++ = (char)('0' + (ax / 10) % 10);
        *p++ = (char)('0' + ax % 10);
    }
    return (int)(p - out);
}

/* One value as "%.17g" writes it; returns the length, -1 on a memory error. */
static inline int format_value(char *out, double v)
{
    uint64_t n;
    int x;
    if (v == 0.0) {                       /* "0", "-0" */
        int negative = signbit(v) != 0;
        out[0] = '-';
        out[negative] = '0';
        return 1 + negative;
    }
    if (digits17(fabs(v), &n, &x))
        return format_exact(out, signbit(v) != 0, n, x);
    char *s = PyOS_double_to_string(v, 'g', 17, 0, NULL);
    if (s == NULL)
        return -1;
    size_t len = strlen(s);
    if (len >= MAX_CHARS)
        len = MAX_CHARS - 1;
    memcpy(out, s, len);
    PyMem_Free(s);
    return (int)len;
}

static PyObject *csv_text(PyObject *self, PyObject *arg)
{
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0)
        return NULL;
    if (view.ndim != 2 || view.itemsize != 8 || view.format == NULL || strcmp(view.format, "d") != 0) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_TypeError, "csv_text takes a C-contiguous 2-D float64 array");
        return NULL;
    }
    Py_ssize_t rows = view.shape[0], cols = view.shape[1];
    if (rows == 0 || cols == 0) {
        PyBuffer_Release(&view);
        return PyUnicode_FromString("");
    }
    const double *data = (const double *)view.buf;
    size_t cap = (size_t)rows * (size_t)cols * (MAX_CHARS + 1) + 1;
    char *buf = PyMem_Malloc(cap);
    if (buf == NULL) {
        PyBuffer_Release(&view);
        return PyErr_NoMemory();
    }
    char *p = buf;
    for (Py_ssize_t r = 0; r < rows; r++) {
        for (Py_ssize_t c = 0; c < cols; c++) {
            int len = format_value(p, data[r * cols + c]);
            if (len < 0) {
                PyMem_Free(buf);
                PyBuffer_Release(&view);
                return PyErr_NoMemory();
            }
            p += len;
            *p++ = c + 1 < cols ? ',' : '\n';
        }
    }
    PyBuffer_Release(&view);
    PyObject *text = PyUnicode_DecodeASCII(buf, p - buf, NULL);
    PyMem_Free(buf);
    return text;
}

/* the stepping loop (_loop.c) */
PyObject *loop_new(PyObject *self, PyObject *args);
PyObject *fetch_mask(PyObject *self, PyObject *args);
PyObject *loop_record_into(PyObject *self, PyObject *args);
PyObject *loop_run(PyObject *self, PyObject *args);
PyObject *loop_state(PyObject *self, PyObject *capsule);
PyObject *replay_calls(PyObject *self, PyObject *args);
PyObject *loop_event(PyObject *self, PyObject *capsule);
PyObject *loop_events_applied(PyObject *self, PyObject *args);

static PyMethodDef methods[] = {
    {"csv_text", csv_text, METH_O,
     "csv_text(rows) -> str: a C-contiguous 2-D float64 array as CSV rows, each value as \"%.17g\" writes it."},
    {"loop_new", loop_new, METH_VARARGS, "loop_new(spec, initial, record_ticks, masks, pending, sink, lazy): "
     "a stepping loop (orchestrator/cosim/compiled_loop.py)."},
    {"fetch_mask", fetch_mask, METH_VARARGS, "fetch_mask(plan, record_ticks, k0, k1) -> bytes: fetch flags of "
     "steps k0 <= k < k1 (orchestrator/cosim/compiled_loop.py)."},
    {"loop_record_into", loop_record_into, METH_VARARGS, "loop_record_into(loop, data, ticks, count, bound): "
     "the loop's record rows written into these buffers (cosim/recording.py)."},
    {"loop_run", loop_run, METH_VARARGS, "loop_run(loop, max_macro, max_seconds) -> (code, macro steps, tick)."},
    {"loop_state", loop_state, METH_O, "loop_state(loop) -> dict: the loop's state."},
    {"loop_event", loop_event, METH_O, "loop_event(loop) -> (node, first event not applied, time of its last step)."},
    {"loop_events_applied", loop_events_applied, METH_VARARGS, "loop_events_applied(loop, node, position)."},
    {"replay_calls", replay_calls, METH_VARARGS, "replay_calls(spec, ops, values) -> calls made (the benchmark's "
     "compiled same-calls floor)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native", "Compiled helpers of the master.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__native(void)
{
    fill_pow5();
    return PyModule_Create(&module);
}
