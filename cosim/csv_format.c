/*
 * Rows of doubles as CSV text, each value as printf's "%.17g" prints it (see cosim/csv_format.py).
 *
 * 17 significant digits, correctly rounded (ties to even), read back as the same double.
 * The digits of x = m * 2^e (m < 2^53) are N = round(x * 10^s) with 10^16 <= N < 10^17,
 * computed exactly in 128-bit integers as m * 5^s * 2^(e + s) for 0 <= s <= 27 (5^27 < 2^63):
 * every |x| in [1e-11, 1e17). Other values (and none is rare in a result file: zeros,
 * NaN and infinities are handled first) go through snprintf, whose output is the same.
 * NaN prints "nan" whatever its sign bit, as Python's '%.17g' does.
 *
 * Plain C99 plus the compiler's unsigned __int128 (gcc, clang); loaded with ctypes.CDLL, so a
 * call releases the GIL.
 */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define EXPORT __attribute__((visibility("default")))
typedef unsigned __int128 u128;

static const char PAIRS[] = "00010203040506070809101112131415161718192021222324252627282930313233343536373839404142434445464748495051525354555657585960616263646566676869707172737475767778798081828384858687888990919293949596979899";
static const uint64_t P16 = 10000000000000000ULL;  /* 10^16 */
static const uint64_t P17 = 100000000000000000ULL; /* 10^17 */

static const uint64_t POW5[28] = {1ULL, 5ULL, 25ULL, 125ULL, 625ULL, 3125ULL, 15625ULL, 78125ULL, 390625ULL, 1953125ULL, 9765625ULL, 48828125ULL, 244140625ULL, 1220703125ULL, 6103515625ULL, 30517578125ULL, 152587890625ULL, 762939453125ULL, 3814697265625ULL, 19073486328125ULL, 95367431640625ULL, 476837158203125ULL, 2384185791015625ULL, 11920928955078125ULL, 59604644775390625ULL, 298023223876953125ULL, 1490116119384765625ULL, 7450580596923828125ULL};

/* N = round(m * 10^s * 2^e) (ties to even) if it is < 2 * 10^17, else P17 * 2 (too big). */
static uint64_t scaled(uint64_t m, int e, int s) {
    u128 num = (u128)m * POW5[s];
    int shift = e + s;
    if (shift >= 0) {
        if (shift >= 60 || num > (u128)(2 * P17) >> shift) return 2 * P17;
        return (uint64_t)(num << shift);
    }
    int r = -shift;
    if (r >= 127) return 0;
    u128 q = num >> r;
    u128 rem = num - (q << r);
    u128 half = (u128)1 << (r - 1);
    if (rem > half || (rem == half && (q & 1))) q += 1;
    return q > (u128)(2 * P17) ? 2 * P17 : (uint64_t)q;
}

/* Decimal exponent estimate of m * 2^e (m normalised): floor((e + 52) * log10(2)), may be one
 * too low; the caller corrects it. */
static int exponent10(int e2) {
    long v = (long)(e2 + 52) * 78913L; /* 78913 / 2^18 = log10(2) to 7 digits */
    return (int)(v >= 0 ? v >> 18 : -((-v + (1L << 18) - 1) >> 18));
}

/* Writes "%.17g" of x at p (at most 24 chars); returns the length. */
static int format_g17(double x, char *p) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    int negative = (int)(bits >> 63);
    int biased = (int)((bits >> 52) & 0x7ff);
    uint64_t fraction = bits & ((1ULL << 52) - 1);
    char *start = p;
    if (biased == 0x7ff) {
        if (fraction) {
            memcpy(p, "nan", 3);
            return 3;
        }
        if (negative) *p++ = '-';
        memcpy(p, "inf", 3);
        return (int)(p - start) + 3;
    }
    if (biased == 0 && fraction == 0) {
        if (negative) *p++ = '-';
        *p++ = '0';
        return (int)(p - start);
    }
    if (biased == 0) /* subnormal: far below 1e-11 */
        return snprintf(p, 32, "%.17g", x);
    uint64_t m = fraction | (1ULL << 52);
    int e2 = biased - 1075;
    int X = exponent10(e2);
    uint64_t n = 0;
    int found = 0;
    for (int tries = 0; tries < 4; tries++) {
        int s = 16 - X;
        if (s < 0 || s > 27) break;
        n = scaled(m, e2, s);
        if (n >= P17) {
            X += 1;
        } else if (n < P16) {
            X -= 1;
        } else {
            found = 1;
            break;
        }
    }
    if (!found) return snprintf(p, 32, "%.17g", x);
    char digits[18];
    digits[0] = (char)('0' + n / P16);
    n %= P16;
    for (int k = 16; k > 0; k -= 2) { /* two digits at a time */
        memcpy(digits + k - 1, PAIRS + 2 * (n % 100), 2);
        n /= 100;
    }
    int len = 17;
    while (len > 1 && digits[len - 1] == '0') len--;
    if (negative) *p++ = '-';
    if (X < -4) { /* exponential (X >= 17 does not reach here: s >= 0) */
        *p++ = digits[0];
        if (len > 1) {
            *p++ = '.';
            memcpy(p, digits + 1, (size_t)(len - 1));
            p += len - 1;
        }
        int ex = -X;
        *p++ = 'e';
        *p++ = '-';
        if (ex >= 100) *p++ = (char)('0' + ex / 100);
        *p++ = (char)('0' + (ex / 10) % 10);
        *p++ = (char)('0' + ex % 10);
    } else if (X >= 0) {
        int whole = X + 1;
        if (len <= whole) {
            memcpy(p, digits, (size_t)len);
            p += len;
            for (int k = len; k < whole; k++) *p++ = '0';
        } else {
            memcpy(p, digits, (size_t)whole);
            p += whole;
            *p++ = '.';
            memcpy(p, digits + whole, (size_t)(len - whole));
            p += len - whole;
        }
    } else {
        *p++ = '0';
        *p++ = '.';
        for (int k = 0; k < -X - 1; k++) *p++ = '0';
        memcpy(p, digits, (size_t)len);
        p += len;
    }
    return (int)(p - start);
}

/* rows x cols values (row-major) as CSV lines (',' between values, '\n' after each row) into
 * out (capacity >= rows * (cols * 25 + 1)); returns the bytes written, or -1 if out is too small. */
EXPORT int64_t csv_format_rows(const double *values, int64_t rows, int64_t cols, char *out,
                               int64_t capacity) {
    if (rows * (cols * 25 + 1) > capacity) return -1;
    char *p = out;
    for (int64_t i = 0; i < rows; i++) {
        const double *row = values + i * cols;
        for (int64_t j = 0; j < cols; j++) {
            p += format_g17(row[j], p);
            *p++ = j + 1 < cols ? ',' : '\n';
        }
        if (cols == 0) *p++ = '\n';
    }
    return (int64_t)(p - out);
}
