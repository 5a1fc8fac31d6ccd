#include "nf_duty.h"

#define WINDOW_NS 1000000000ull

static uint64_t capacity(const struct nf_duty *d)
{
    return (uint64_t)d->ppm * (WINDOW_NS / 1000000ull);
}

void nf_duty_init(struct nf_duty *d, uint32_t ppm, uint64_t now_ns)
{
    d->ppm = ppm > 1000000u ? 1000000u : ppm;
    d->tokens_ns = capacity(d);
    d->refilled_at_ns = now_ns;
}

uint64_t nf_duty_available(struct nf_duty *d, uint64_t now_ns)
{
    uint64_t elapsed = now_ns > d->refilled_at_ns ? now_ns - d->refilled_at_ns : 0;
    d->refilled_at_ns = now_ns;
    if (elapsed > WINDOW_NS) {
        elapsed = WINDOW_NS; /* full after one window anyway; keeps the product in range */
    }
    d->tokens_ns += elapsed * d->ppm / 1000000ull;
    if (d->tokens_ns > capacity(d)) {
        d->tokens_ns = capacity(d);
    }
    return d->tokens_ns;
}

bool nf_duty_charge(struct nf_duty *d, uint64_t on_ns, uint64_t now_ns)
{
    if (nf_duty_available(d, now_ns) < on_ns) {
        return false;
    }
    d->tokens_ns -= on_ns;
    return true;
}

void nf_duty_refund(struct nf_duty *d, uint64_t unused_ns)
{
    d->tokens_ns += unused_ns;
    if (d->tokens_ns > capacity(d)) {
        d->tokens_ns = capacity(d);
    }
}
