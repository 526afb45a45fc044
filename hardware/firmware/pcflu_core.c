/* pcflu_core.c - portable core of the PCFLU firmware (see pcflu_core.h, hardware/protocol.md). */
#include "pcflu_core.h"

static const char hex_digits[] = "0123456789ABCDEF";

uint8_t pcflu_checksum(const char *s, size_t n)
{
    uint8_t x = 0;
    for (size_t k = 0; k < n; k++) {
        x ^= (uint8_t)s[k];
    }
    return x;
}

int pcflu_frame(char *out, size_t cap, const char *body, size_t body_len)
{
    if (cap < body_len + 7) { /* '$' body '*' H H '\r' '\n' NUL */
        return PCFLU_E_SPACE;
    }
    uint8_t x = pcflu_checksum(body, body_len);
    size_t n = 0;
    out[n++] = '$';
    for (size_t k = 0; k < body_len; k++) {
        out[n++] = body[k];
    }
    out[n++] = '*';
    out[n++] = hex_digits[x >> 4];
    out[n++] = hex_digits[x & 0x0F];
    out[n++] = '\r';
    out[n++] = '\n';
    out[n] = '\0';
    return (int)n;
}

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

int pcflu_unframe(const char *line, size_t n, const char **body, size_t *body_len)
{
    if (n > 0 && line[n - 1] == '\n') n--;
    if (n > 0 && line[n - 1] == '\r') n--;
    if (n < 4 || n > PCFLU_MAX_LINE - 3 || line[0] != '$' || line[n - 3] != '*') {
        return PCFLU_E_FRAME;
    }
    size_t len = n - 4;
    for (size_t k = 1; k <= len; k++) {
        char c = line[k];
        if (c < 0x20 || c > 0x7E || c == '$' || c == '*') {
            return PCFLU_E_FRAME;
        }
    }
    int hi = hex_value(line[n - 2]);
    int lo = hex_value(line[n - 1]);
    if (hi < 0 || lo < 0 || (uint8_t)(hi * 16 + lo) != pcflu_checksum(line + 1, len)) {
        return PCFLU_E_CHECKSUM;
    }
    *body = line + 1;
    *body_len = len;
    return PCFLU_OK;
}

/* Append helpers: each returns the new length or a negative error. */
static int put_char(char *out, size_t cap, int n, char c)
{
    if (n < 0 || (size_t)n + 1 >= cap) return PCFLU_E_SPACE;
    out[n] = c;
    return n + 1;
}

static int put_str(char *out, size_t cap, int n, const char *s)
{
    while (*s && n >= 0) n = put_char(out, cap, n, *s++);
    return n;
}

static int put_uint(char *out, size_t cap, int n, uint32_t v, int min_digits)
{
    char digits[10];
    int k = 0;
    do {
        digits[k++] = (char)('0' + v % 10);
        v /= 10;
    } while (v > 0 || k < min_digits);
    while (k > 0 && n >= 0) n = put_char(out, cap, n, digits[--k]);
    return n;
}

/* milli-units as "-?I.FFF" */
static int put_milli(char *out, size_t cap, int n, int32_t v)
{
    uint32_t mag = v < 0 ? (uint32_t)(-(int64_t)v) : (uint32_t)v;
    if (v < 0) n = put_char(out, cap, n, '-');
    n = put_uint(out, cap, n, mag / 1000, 1);
    n = put_char(out, cap, n, '.');
    return put_uint(out, cap, n, mag % 1000, 3);
}

int32_t pcflu_gain_factor(uint8_t gain_index)
{
    return gain_index == 0 ? 1 : (gain_index == 1 ? 10 : 100);
}

int pcflu_format_measurement(char *out, size_t cap, const pcflu_measurement *m)
{
    char body[PCFLU_MAX_LINE];
    int n = put_str(body, sizeof body, 0, "PCFLU,");
    n = put_uint(body, sizeof body, n, m->seq, 1);
    n = put_char(body, sizeof body, n, ',');
    n = put_uint(body, sizeof body, n, m->board_ms, 1);
    for (int ch = 0; ch < PCFLU_CHANNELS; ch++) {
        n = put_char(body, sizeof body, n, ',');
        n = put_milli(body, sizeof body, n, m->conc_mppb[ch]);
    }
    for (int ch = 0; ch < PCFLU_CHANNELS; ch++) {
        n = put_char(body, sizeof body, n, ',');
        n = put_uint(body, sizeof body, n, (uint32_t)pcflu_gain_factor(m->gain_index[ch]), 1);
    }
    n = put_char(body, sizeof body, n, ',');
    for (int shift = 12; shift >= 0; shift -= 4) {
        n = put_char(body, sizeof body, n, hex_digits[(m->status >> shift) & 0x0F]);
    }
    if (n < 0) return n;
    return pcflu_frame(out, cap, body, (size_t)n);
}

/* Split body at ',' into at most max_fields (start, length) pairs; return the count or -1 if more. */
static int split_fields(const char *body, size_t len, const char **start, size_t *flen, int max_fields)
{
    int count = 0;
    size_t begin = 0;
    for (size_t k = 0; k <= len; k++) {
        if (k == len || body[k] == ',') {
            if (count == max_fields) return -1;
            start[count] = body + begin;
            flen[count] = k - begin;
            count++;
            begin = k + 1;
        }
    }
    return count;
}

static int field_is(const char *s, size_t n, const char *word)
{
    size_t k = 0;
    for (; k < n; k++) {
        if (word[k] == '\0' || word[k] != s[k]) return 0;
    }
    return word[k] == '\0';
}

/* Unsigned decimal of 1..6 digits; -1 if not a number. */
static int32_t parse_uint(const char *s, size_t n)
{
    if (n == 0 || n > 6) return -1;
    int32_t v = 0;
    for (size_t k = 0; k < n; k++) {
        if (s[k] < '0' || s[k] > '9') return -1;
        v = v * 10 + (s[k] - '0');
    }
    return v;
}

static int gain_index_of(int32_t factor)
{
    return factor == 1 ? 0 : (factor == 10 ? 1 : (factor == 100 ? 2 : -1));
}

int pcflu_parse_command(const char *line, size_t n, pcflu_command *cmd)
{
    const char *body;
    size_t len;
    int err = pcflu_unframe(line, n, &body, &len);
    if (err) return err;
    const char *f[8];
    size_t fl[8];
    int nf = split_fields(body, len, f, fl, 8);
    if (nf < 0) return PCFLU_E_FIELDS;
    if (nf < 2 || !field_is(f[0], fl[0], "PCCMD")) return PCFLU_E_UNKNOWN;
    if (field_is(f[1], fl[1], "GAIN")) {
        cmd->kind = PCFLU_CMD_GAIN_AUTO;
        if (nf == 3 && field_is(f[2], fl[2], "AUTO")) {
            cmd->kind = PCFLU_CMD_GAIN_AUTO;
            return PCFLU_OK;
        }
        if (nf >= 3 && field_is(f[2], fl[2], "FIXED")) {
            if (nf != 3 + PCFLU_CHANNELS) return PCFLU_E_FIELDS;
            for (int ch = 0; ch < PCFLU_CHANNELS; ch++) {
                int g = gain_index_of(parse_uint(f[3 + ch], fl[3 + ch]));
                if (g < 0) return PCFLU_E_VALUE;
                cmd->gain_index[ch] = (uint8_t)g;
            }
            cmd->kind = PCFLU_CMD_GAIN_FIXED;
            return PCFLU_OK;
        }
        return nf == 3 ? PCFLU_E_VALUE : PCFLU_E_FIELDS;
    }
    if (field_is(f[1], fl[1], "RATE")) {
        cmd->kind = PCFLU_CMD_RATE;
        if (nf != 3) return PCFLU_E_FIELDS;
        int32_t hz = parse_uint(f[2], fl[2]);
        if (hz != 1 && hz != 2 && hz != 4 && hz != 5 && hz != 10) return PCFLU_E_VALUE;
        cmd->rate_hz = (uint8_t)hz;
        return PCFLU_OK;
    }
    if (field_is(f[1], fl[1], "BLANK")) {
        cmd->kind = PCFLU_CMD_BLANK_MEASURE;
        if (nf == 2) {
            return PCFLU_OK;
        }
        if (nf != 2 + PCFLU_CHANNELS) return PCFLU_E_FIELDS;
        for (int ch = 0; ch < PCFLU_CHANNELS; ch++) {
            int32_t mv = parse_uint(f[2 + ch], fl[2 + ch]);
            if (mv < 0 || mv > PCFLU_VREF_UV / 1000) return PCFLU_E_VALUE;
            cmd->blank_mv[ch] = mv;
        }
        cmd->kind = PCFLU_CMD_BLANK_SET;
        return PCFLU_OK;
    }
    return PCFLU_E_UNKNOWN;
}

const char *pcflu_command_name(pcflu_command_kind kind)
{
    switch (kind) {
    case PCFLU_CMD_GAIN_AUTO:
    case PCFLU_CMD_GAIN_FIXED:
        return "GAIN";
    case PCFLU_CMD_RATE:
        return "RATE";
    default:
        return "BLANK";
    }
}

static const char *error_reason(int err)
{
    switch (err) {
    case PCFLU_E_FRAME:
        return "FRAME";
    case PCFLU_E_CHECKSUM:
        return "CHECKSUM";
    case PCFLU_E_UNKNOWN:
        return "UNKNOWN";
    case PCFLU_E_FIELDS:
        return "FIELDS";
    default:
        return "VALUE";
    }
}

int pcflu_format_ack(char *out, size_t cap, const char *name, int err)
{
    char body[PCFLU_MAX_LINE];
    int n = put_str(body, sizeof body, 0, "PCACK,");
    n = put_str(body, sizeof body, n, name);
    if (err == PCFLU_OK) {
        n = put_str(body, sizeof body, n, ",OK");
    } else {
        n = put_str(body, sizeof body, n, ",ERR,");
        n = put_str(body, sizeof body, n, error_reason(err));
    }
    if (n < 0) return n;
    return pcflu_frame(out, cap, body, (size_t)n);
}

int32_t pcflu_adc_to_uv(uint32_t adc_sum, uint8_t n_avg)
{
    int64_t den = (int64_t)PCFLU_ADC_COUNTS * n_avg;
    return (int32_t)(((int64_t)adc_sum * PCFLU_VREF_UV + den / 2) / den);
}

int32_t pcflu_conc_mppb(int32_t v_uv, int32_t blank_uv, int32_t scale_mppb_per_v, uint8_t gain_index)
{
    int64_t num = (int64_t)scale_mppb_per_v * ((int64_t)v_uv - blank_uv);
    int64_t den = 1000000LL * pcflu_gain_factor(gain_index);
    /* round half away from zero */
    return (int32_t)(num >= 0 ? (num + den / 2) / den : -((-num + den / 2) / den));
}

int pcflu_auto_gain(pcflu_gain_state *s, uint16_t adc_avg)
{
    if (s->settle > 0) {
        s->settle--;
        return 0;
    }
    if (adc_avg < PCFLU_UP_COUNTS && s->gain_index < 2) {
        s->gain_index++;
    } else if (adc_avg > PCFLU_DOWN_COUNTS && s->gain_index > 0) {
        s->gain_index--;
    } else {
        return 0;
    }
    s->settle = PCFLU_SETTLE_SAMPLES;
    return 1;
}
