/* Checks the C encoder byte for byte against docs/protocol-vectors.json (the file the Python tests
 * use too). Usage: test_frame_encoder [path/to/protocol-vectors.json]. Exit 0 when every "frame" and
 * "hid" vector with fields encodes to its hex; prints one line per vector.
 * A tiny JSON parser is enough: the file is ours, machine-written, and small. */
#include "frame_encoder.h"

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef enum { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ } jtype;
typedef struct jval {
    jtype type;
    char *text;            /* J_NUM: the literal; J_STR: the string (no escapes beyond \" and \\) */
    struct jval **items;   /* J_ARR, J_OBJ values */
    char **keys;           /* J_OBJ keys */
    size_t n;
} jval;

static const char *src;

static void skip_ws(void) { while (*src && isspace((unsigned char)*src)) src++; }

static jval *new_val(jtype t) { jval *v = calloc(1, sizeof *v); v->type = t; return v; }

static char *parse_string_raw(void)
{
    size_t cap = 64, n = 0;
    char *s = malloc(cap);
    src++; /* opening quote */
    while (*src && *src != '"') {
        char c = *src++;
        if (c == '\\' && *src) c = *src++;
        if (n + 2 > cap) s = realloc(s, cap *= 2);
        s[n++] = c;
    }
    if (*src == '"') src++;
    s[n] = 0;
    return s;
}

static jval *parse_value(void);

static void push(jval *v, char *key, jval *item)
{
    v->items = realloc(v->items, (v->n + 1) * sizeof *v->items);
    v->items[v->n] = item;
    if (v->type == J_OBJ) {
        v->keys = realloc(v->keys, (v->n + 1) * sizeof *v->keys);
        v->keys[v->n] = key;
    }
    v->n++;
}

static jval *parse_value(void)
{
    skip_ws();
    if (*src == '{') {
        jval *v = new_val(J_OBJ);
        src++;
        for (;;) {
            skip_ws();
            if (*src == '}') { src++; return v; }
            if (*src != '"') return NULL;
            char *key = parse_string_raw();
            skip_ws();
            if (*src++ != ':') return NULL;
            jval *item = parse_value();
            if (!item) return NULL;
            push(v, key, item);
            skip_ws();
            if (*src == ',') src++;
        }
    }
    if (*src == '[') {
        jval *v = new_val(J_ARR);
        src++;
        for (;;) {
            skip_ws();
            if (*src == ']') { src++; return v; }
            jval *item = parse_value();
            if (!item) return NULL;
            push(v, NULL, item);
            skip_ws();
            if (*src == ',') src++;
        }
    }
    if (*src == '"') { jval *v = new_val(J_STR); v->text = parse_string_raw(); return v; }
    if (!strncmp(src, "null", 4)) { src += 4; return new_val(J_NULL); }
    if (!strncmp(src, "true", 4)) { src += 4; jval *v = new_val(J_BOOL); v->text = "1"; return v; }
    if (!strncmp(src, "false", 5)) { src += 5; jval *v = new_val(J_BOOL); v->text = "0"; return v; }
    if (*src == '-' || isdigit((unsigned char)*src)) {
        const char *start = src;
        while (*src && (isdigit((unsigned char)*src) || strchr("+-.eE", *src))) src++;
        jval *v = new_val(J_NUM);
        v->text = strndup(start, (size_t)(src - start));
        return v;
    }
    return NULL;
}

static jval *get(const jval *obj, const char *key)
{
    if (!obj || obj->type != J_OBJ) return NULL;
    for (size_t i = 0; i < obj->n; i++)
        if (!strcmp(obj->keys[i], key)) return obj->items[i];
    return NULL;
}

static int floats(const jval *arr, float *out, size_t n)
{
    if (!arr || arr->type != J_ARR || arr->n != n) return 0;
    for (size_t i = 0; i < n; i++)
        out[i] = (float)strtod(arr->items[i]->text, NULL);
    return 1;
}

static int fill_frame(const jval *fields, ha_frame_t *f)
{
    memset(f, 0, sizeof *f);
    jval *seq = get(fields, "sequence"), *t = get(fields, "device_time_ns");
    if (!seq || !t) return 0;
    f->sequence = (uint32_t)strtoull(seq->text, NULL, 10);
    f->device_time_ns = (int64_t)strtoll(t->text, NULL, 10);  /* exact: never through a double */
    if (!floats(get(fields, "position_mm"), f->position_mm, 3)) return 0;
    if (!floats(get(fields, "rotation_cm"), f->rotation_cm, 9)) return 0;
    jval *b = get(fields, "buttons"), *s = get(fields, "status");
    f->buttons = b ? (uint8_t)atoi(b->text) : 0;
    f->status = s ? (uint8_t)atoi(s->text) : 0;
    jval *j = get(fields, "joints_rad"), *g = get(fields, "gimbal_rad");
    if (j && j->type != J_NULL) { if (!floats(j, f->joints_rad, 3)) return 0; f->has_joints = 1; }
    if (g && g->type != J_NULL) { if (!floats(g, f->gimbal_rad, 3)) return 0; f->has_gimbal = 1; }
    return 1;
}

static void to_hex(const uint8_t *b, size_t n, char *out)
{
    for (size_t i = 0; i < n; i++) sprintf(out + 2 * i, "%02x", b[i]);
    out[2 * n] = 0;
}

int main(int argc, char **argv)
{
    const char *path = argc > 1 ? argv[1] : "../../docs/protocol-vectors.json";
    FILE *fp = fopen(path, "rb");
    if (!fp) { perror(path); return 2; }
    fseek(fp, 0, SEEK_END);
    long size = ftell(fp);
    fseek(fp, 0, SEEK_SET);
    char *text = malloc((size_t)size + 1);
    if (fread(text, 1, (size_t)size, fp) != (size_t)size) { fprintf(stderr, "%s: short read\n", path); return 2; }
    text[size] = 0;
    fclose(fp);
    src = text;
    jval *root = parse_value();
    jval *vectors = get(root, "vectors");
    if (!vectors || vectors->type != J_ARR) { fprintf(stderr, "%s: no \"vectors\" array\n", path); return 2; }

    /* the check value every CRC-32/ISO-HDLC implementation must give */
    if (ha_crc32((const uint8_t *)"123456789", 9) != 0xCBF43926u) { fprintf(stderr, "crc32 check value wrong\n"); return 1; }

    int checked = 0, failed = 0;
    for (size_t i = 0; i < vectors->n; i++) {
        jval *v = vectors->items[i];
        jval *name = get(v, "name"), *kind = get(v, "kind"), *hex = get(v, "hex"), *fields = get(v, "fields");
        if (!fields || !kind || !hex) continue;  /* error and stream vectors are decoder tests */
        ha_frame_t f;
        if (!fill_frame(fields, &f)) { printf("FAIL %s: cannot read fields\n", name->text); failed++; continue; }
        uint8_t buf[HA_HID_REPORT_SIZE + HA_MAX_FRAME];
        size_t n = !strcmp(kind->text, "hid") ? ha_encode_hid_report(&f, buf, sizeof buf)
                                              : ha_encode_frame(&f, buf, sizeof buf);
        char got[2 * sizeof buf + 1];
        to_hex(buf, n, got);
        checked++;
        if (strcmp(got, hex->text)) {
            printf("FAIL %s\n  want %s\n  got  %s\n", name->text, hex->text, got);
            failed++;
        } else {
            printf("ok   %s (%zu bytes)\n", name->text, n);
        }
    }
    printf("%d vectors checked, %d failed\n", checked, failed);
    return failed || checked == 0 ? 1 : 0;
}
