/* hapticalign stylus frame protocol v1: encoder. See frame_encoder.h and docs/protocol.md. */
#include "frame_encoder.h"

#include <string.h>

uint32_t ha_crc32(const uint8_t *data, size_t len)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < len; i++) {
        crc ^= data[i];
        for (int k = 0; k < 8; k++)
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return crc ^ 0xFFFFFFFFu;
}

static uint8_t *put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
    return p + 4;
}

static uint8_t *put_i64(uint8_t *p, int64_t v)
{
    uint64_t u = (uint64_t)v;
    for (int i = 0; i < 8; i++)
        p[i] = (uint8_t)(u >> (8 * i));
    return p + 8;
}

static uint8_t *put_f32(uint8_t *p, float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);  /* IEEE 754 binary32 assumed (every platform OpenHaptics runs on) */
    return put_u32(p, u);
}

void ha_frame_set_transform(ha_frame_t *f, const double m[16])
{
    static const int rot_index[9] = {0, 1, 2, 4, 5, 6, 8, 9, 10};
    for (int i = 0; i < 9; i++)
        f->rotation_cm[i] = (float)m[rot_index[i]];
    for (int i = 0; i < 3; i++)
        f->position_mm[i] = (float)m[12 + i];
}

/* version | length | payload | CRC into out; returns its size. */
static size_t encode_body(const ha_frame_t *f, uint8_t *out)
{
    uint8_t content = (uint8_t)((f->has_joints ? HA_CONTENT_JOINTS : 0) | (f->has_gimbal ? HA_CONTENT_GIMBAL : 0));
    size_t length = HA_BASE_PAYLOAD + (f->has_joints ? 12 : 0) + (f->has_gimbal ? 12 : 0);
    uint8_t *p = out;
    *p++ = HA_PROTOCOL_VERSION;
    *p++ = (uint8_t)length;
    *p++ = content;
    *p++ = f->buttons;
    *p++ = f->status;
    *p++ = 0;
    p = put_u32(p, f->sequence);
    p = put_i64(p, f->device_time_ns);
    for (int i = 0; i < 3; i++)
        p = put_f32(p, f->position_mm[i]);
    for (int i = 0; i < 9; i++)
        p = put_f32(p, f->rotation_cm[i]);
    if (f->has_joints)
        for (int i = 0; i < 3; i++)
            p = put_f32(p, f->joints_rad[i]);
    if (f->has_gimbal)
        for (int i = 0; i < 3; i++)
            p = put_f32(p, f->gimbal_rad[i]);
    p = put_u32(p, ha_crc32(out, (size_t)(p - out)));
    return (size_t)(p - out);
}

size_t ha_encode_frame(const ha_frame_t *f, uint8_t *out, size_t cap)
{
    if (cap < HA_MAX_FRAME)
        return 0;
    out[0] = HA_SYNC0;
    out[1] = HA_SYNC1;
    return 2 + encode_body(f, out + 2);
}

size_t ha_encode_hid_report(const ha_frame_t *f, uint8_t *out, size_t cap)
{
    if (cap < HA_HID_REPORT_SIZE)
        return 0;
    memset(out, 0, HA_HID_REPORT_SIZE);
    out[0] = HA_HID_REPORT_ID;
    encode_body(f, out + 1);
    return HA_HID_REPORT_SIZE;
}
