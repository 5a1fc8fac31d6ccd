#include "eth.h"

#include "cmsdk.h"

/* LAN9118 registers (SMSC datasheet, section 5), 32-bit access at 0x40200000 on AN385/386. */
#define ETH_BASE 0x40200000u
#define ETH(off) NF_REG(ETH_BASE + (off))
#define RX_DATA_FIFO 0x00u
#define TX_DATA_FIFO 0x20u
#define RX_STATUS_FIFO 0x40u
#define TX_STATUS_FIFO 0x48u
#define ID_REV 0x50u
#define IRQ_CFG 0x54u
#define INT_STS 0x58u
#define INT_EN 0x5Cu
#define FIFO_INT 0x68u
#define TX_CFG 0x70u
#define RX_FIFO_INF 0x7Cu
#define TX_FIFO_INF 0x80u
#define MAC_CSR_CMD 0xA4u
#define MAC_CSR_DATA 0xA8u

#define IRQ_CFG_EN_HIGH_PUSHPULL 0x111u
#define INT_RSFL 0x8u /* RX status FIFO above its level */
#define TX_CFG_TX_ON 0x2u
#define MAC_CSR_BUSY 0x80000000u
#define MAC_CR 1u
#define MAC_CR_RXEN 0x4u
#define MAC_CR_TXEN 0x8u
#define MAC_CR_FDPX 0x00100000u
#define MAC_CR_PRMS 0x00040000u /* promiscuous: the peer is a point-to-point socket */
#define TX_CMD_A_FIRST 0x2000u
#define TX_CMD_A_LAST 0x1000u

#define HEADER 14u

static const uint8_t header[HEADER] = {
    0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF,       /* to whoever listens on the link */
    0x02, 0x4E, 0x46, 0x00, 0x00, 0x01,       /* locally administered "NF" address */
    (uint8_t)(NF_ETH_TYPE >> 8), (uint8_t)NF_ETH_TYPE,
};

static uint32_t tx_words[(HEADER + NF_ETH_MAX_PAYLOAD + 3u) / 4u];
static uint32_t rx_words[(2048u + 3u) / 4u];

int nf_eth_init(void)
{
    if ((ETH(ID_REV) >> 16) != 0x0118u) {
        return -1;
    }
    ETH(MAC_CSR_DATA) = MAC_CR_RXEN | MAC_CR_TXEN | MAC_CR_FDPX | MAC_CR_PRMS;
    ETH(MAC_CSR_CMD) = MAC_CSR_BUSY | MAC_CR;
    while (ETH(MAC_CSR_CMD) & MAC_CSR_BUSY) {
    }
    ETH(TX_CFG) = TX_CFG_TX_ON;
    ETH(FIFO_INT) = 0; /* interrupt as soon as one frame's status is queued */
    ETH(INT_STS) = 0xFFFFFFFFu;
    ETH(INT_EN) = INT_RSFL;
    ETH(IRQ_CFG) = IRQ_CFG_EN_HIGH_PUSHPULL;
    NF_NVIC_ISER0 = 1u << NF_IRQ_ETH;
    return 0;
}

static void send_frame(const uint8_t *buf, size_t n)
{
    uint8_t *bytes = (uint8_t *)tx_words;
    for (size_t i = 0; i < HEADER; i++) {
        bytes[i] = header[i];
    }
    for (size_t i = 0; i < n; i++) {
        bytes[HEADER + i] = buf[i];
    }
    uint32_t len = (uint32_t)(HEADER + n);
    ETH(TX_DATA_FIFO) = TX_CMD_A_FIRST | TX_CMD_A_LAST | len;
    ETH(TX_DATA_FIFO) = len;
    for (uint32_t w = 0; w < (len + 3u) / 4u; w++) {
        ETH(TX_DATA_FIFO) = tx_words[w]; /* the FIFO takes bytes little-endian */
    }
    while (ETH(TX_FIFO_INF) >> 16) {
        (void)ETH(TX_STATUS_FIFO); /* nothing to learn from a sent frame's status */
    }
}

void nf_eth_write(const uint8_t *buf, size_t n)
{
    while (n) {
        size_t part = n < NF_ETH_MAX_PAYLOAD ? n : NF_ETH_MAX_PAYLOAD;
        send_frame(buf, part);
        buf += part;
        n -= part;
    }
}

void nf_eth_drain(nf_eth_sink sink)
{
    /* Clear first: a frame that lands while we drain raises the interrupt again. */
    ETH(INT_STS) = INT_RSFL;
    while ((ETH(RX_FIFO_INF) >> 16) & 0xFFu) {
        uint32_t status = ETH(RX_STATUS_FIFO);
        uint32_t len = (status >> 16) & 0x3FFFu; /* frame + 4 CRC bytes */
        /* the FIFO holds the frame, then its CRC, in whole words */
        uint32_t words = len >= 4u ? ((len - 4u + 3u) >> 2) + 1u : 0u;
        uint32_t keep = words < sizeof rx_words / 4u ? words : sizeof rx_words / 4u;
        for (uint32_t w = 0; w < words; w++) {
            uint32_t v = ETH(RX_DATA_FIFO);
            if (w < keep) {
                rx_words[w] = v;
            }
        }
        const uint8_t *frame = (const uint8_t *)rx_words;
        size_t size = len >= 4u ? len - 4u : 0u;
        if (size > keep * 4u) {
            continue; /* longer than any frame of ours */
        }
        if (size > HEADER && frame[12] == (uint8_t)(NF_ETH_TYPE >> 8) &&
            frame[13] == (uint8_t)NF_ETH_TYPE) {
            sink(frame + HEADER, size - HEADER);
        }
    }
}
