/* hapticalign stylus frame protocol v1: encoder (pure C99, no SDK). Normative text: docs/protocol.md.
 *
 * Stream frame: A5 5A | version | length | payload[length] | CRC-32 (LE, zlib/ISO-HDLC over
 * version..payload). HID report: id 0x01 | version | length | payload | CRC | zero pad to 96 bytes.
 * All multi-byte fields little-endian. Position in millimetres and rotation column-major, exactly as
 * OpenHaptics reports HD_CURRENT_TRANSFORM; the daemon converts to SI once, on receipt.
 */
#ifndef HAPTICALIGN_FRAME_ENCODER_H
#define HAPTICALIGN_FRAME_ENCODER_H

#include <stddef.h>
#include <stdint.h>

#define HA_PROTOCOL_VERSION 1
#define HA_SYNC0 0xA5
#define HA_SYNC1 0x5A
#define HA_CONTENT_JOINTS 0x01
#define HA_CONTENT_GIMBAL 0x02
#define HA_BUTTON_1 0x01
#define HA_BUTTON_2 0x02
#define HA_STATUS_INKWELL 0x01
#define HA_STATUS_CALIBRATED 0x02
#define HA_STATUS_FAULT 0x04
#define HA_BASE_PAYLOAD 64
#define HA_MAX_FRAME (4 + HA_BASE_PAYLOAD + 24 + 4)
#define HA_HID_REPORT_ID 0x01
#define HA_HID_REPORT_SIZE 96

typedef struct {
    uint32_t sequence;        /* +1 per servo tick, wraps */
    int64_t device_time_ns;   /* the bridge's monotonic clock, ns */
    float position_mm[3];     /* HD_CURRENT_TRANSFORM[12..14], mm */
    float rotation_cm[9];     /* HD_CURRENT_TRANSFORM[0,1,2,4,5,6,8,9,10], column-major */
    uint8_t buttons;          /* HA_BUTTON_* */
    uint8_t status;           /* HA_STATUS_* */
    int has_joints;           /* joints_rad valid: HD_CURRENT_JOINT_ANGLES */
    int has_gimbal;           /* gimbal_rad valid: HD_CURRENT_GIMBAL_ANGLES */
    float joints_rad[3];
    float gimbal_rad[3];
} ha_frame_t;

/* CRC-32 as zlib.crc32 (reflected 0xEDB88320, init and xorout 0xFFFFFFFF). */
uint32_t ha_crc32(const uint8_t *data, size_t len);

/* Fill rotation_cm and position_mm from a 16-double column-major HD_CURRENT_TRANSFORM. */
void ha_frame_set_transform(ha_frame_t *f, const double transform[16]);

/* Encode the stream form into out (cap >= HA_MAX_FRAME); returns the byte count, 0 if cap is too small. */
size_t ha_encode_frame(const ha_frame_t *f, uint8_t *out, size_t cap);

/* Encode the HID input report (cap >= HA_HID_REPORT_SIZE); returns HA_HID_REPORT_SIZE or 0. */
size_t ha_encode_hid_report(const ha_frame_t *f, uint8_t *out, size_t cap);

#endif
