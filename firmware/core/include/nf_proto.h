/* Wire protocol constants (firmware/PROTOCOL.md). */
#ifndef NF_PROTO_H
#define NF_PROTO_H

#include <stdint.h>

#define NF_PROTOCOL_VERSION 1u
#define NF_HEADER_SIZE 6u
#define NF_CRC_SIZE 4u
#define NF_FRAME_OVERHEAD (NF_HEADER_SIZE + NF_CRC_SIZE)
#define NF_SEQ_UNKNOWN 0xFFFFu
#define NF_REPLY_BIT 0x80u
/* Revision e: a pulse request with this bit set in its type is the next frame of a pipelined
 * stream, applied only right after the request whose seq is one less (PROTOCOL.md 3a). */
#define NF_STREAM_BIT 0x40u
/* Requests a host may have outstanding at once (announced in HELLO); the retry cache keeps
 * this many replies. */
#define NF_PIPELINE_WINDOW 8u
/* HELLO capability bit of the core itself (the port's bits come from hal_capabilities()). */
#define NF_CAP_PIPELINE 0x02u

enum nf_msg_type {
    NF_MSG_HELLO = 0x01,
    NF_MSG_INFO = 0x02,
    NF_MSG_SET_VDS = 0x03,
    NF_MSG_PULSE = 0x04,
    NF_MSG_READ = 0x05,
    NF_MSG_PULSE_READ = 0x06,
    NF_MSG_SWEEP = 0x07,
    NF_MSG_STATUS = 0x08,
    NF_MSG_SAFE = 0x09,
    NF_MSG_HEARTBEAT = 0x0A,
    NF_MSG_WAIT = 0x0B,
    NF_MSG_PULSE_READ_UNIFORM = 0x0C,
    NF_MSG_ERROR = 0xFF
};

enum nf_error_code {
    NF_ERR_NONE = 0x00,
    NF_ERR_FRAMING = 0x01,
    NF_ERR_BAD_CRC = 0x02,
    NF_ERR_BAD_LENGTH = 0x03,
    NF_ERR_VERSION = 0x04,
    NF_ERR_UNKNOWN_TYPE = 0x05,
    NF_ERR_LIMIT = 0x06,
    NF_ERR_BUSY = 0x07,
    NF_ERR_INTERLOCK = 0x08,
    NF_ERR_COMPLIANCE = 0x09,
    NF_ERR_DUTY = 0x0A,
    NF_ERR_ABORTED = 0x0B,
    NF_ERR_BAD_ARG = 0x0C,
    NF_ERR_HARDWARE = 0x0D,
    NF_ERR_ORDER = 0x0E
};

enum nf_error_field {
    NF_FIELD_NONE = 0,
    NF_FIELD_AMPLITUDE = 1,
    NF_FIELD_WIDTH = 2,
    NF_FIELD_VDS = 3,
    NF_FIELD_READ_VGS = 4,
    NF_FIELD_SWEEP_VGS = 5,
    NF_FIELD_DWELL = 6,
    NF_FIELD_CELL = 7,
    NF_FIELD_DUTY = 8,
    NF_FIELD_CURRENT = 9,
    NF_FIELD_POINTS = 10
};

#define NF_INDEX_NONE 0xFFFFu
#define NF_ERROR_PAYLOAD_SIZE 10u
#define NF_STATUS_PAYLOAD_SIZE 36u

/* readout range byte */
#define NF_RANGE_GAIN_MASK 0x0Fu
#define NF_RANGE_UNDER 0x40u
#define NF_RANGE_OVER 0x80u

/* STATUS / HEARTBEAT state and flags */
#define NF_STATE_IDLE 0u
#define NF_STATE_PULSING 1u
#define NF_STATE_SWEEPING 2u
#define NF_FLAG_INTERLOCK 0x01u
#define NF_FLAG_WATCHDOG_TRIPPED 0x02u
#define NF_FLAG_HOST_SILENT 0x04u

/* Largest payload for an array of `cells`: max(1024, 4 + 6 cells) rounded up to 4. */
#define NF_MAX_PAYLOAD_FOR(cells) \
    ((((4u + 6u * (cells)) > 1024u ? (4u + 6u * (cells)) : 1024u) + 3u) & ~3u)
/* COBS adds one byte per started 254 bytes. */
#define NF_COBS_MAX_ENCODED(n) ((n) + ((n) + 253u) / 254u + ((n) == 0u ? 1u : 0u))

#endif /* NF_PROTO_H */
