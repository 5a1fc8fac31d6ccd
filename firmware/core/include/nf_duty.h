/* Duty-cycle budget (PROTOCOL.md section 6): on-time in ns, refilled at duty_ppm/1e6 ns per ns
 * elapsed, capacity duty_ppm * 1 s / 1e6. */
#ifndef NF_DUTY_H
#define NF_DUTY_H

#include <stdbool.h>
#include <stdint.h>

struct nf_duty {
    uint32_t ppm;
    uint64_t tokens_ns;
    uint64_t refilled_at_ns;
};

void nf_duty_init(struct nf_duty *d, uint32_t ppm, uint64_t now_ns);
/* Refill up to now, then return the budget left. */
uint64_t nf_duty_available(struct nf_duty *d, uint64_t now_ns);
/* Charge on_ns if the budget covers it; false (and nothing charged) otherwise. */
bool nf_duty_charge(struct nf_duty *d, uint64_t on_ns, uint64_t now_ns);

/* Give back on-time that was charged but not used (a pulse cut short), up to the capacity. */
void nf_duty_refund(struct nf_duty *d, uint64_t unused_ns);

#endif /* NF_DUTY_H */
