/* A tiny test runner that builds for the host and for Cortex-M (semihosting): no framework,
 * printf only, and the process exit code is the number of failed checks. */
#ifndef NF_TEST_H
#define NF_TEST_H

#include <stdio.h>

extern int nf_test_failures;
extern int nf_test_checks;

#define NF_CHECK(cond)                                                                     \
    do {                                                                                   \
        nf_test_checks++;                                                                  \
        if (!(cond)) {                                                                     \
            nf_test_failures++;                                                            \
            printf("%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond);                \
        }                                                                                  \
    } while (0)

#define NF_CHECK_EQ(a, b)                                                                  \
    do {                                                                                   \
        long long nf_a_ = (long long)(a), nf_b_ = (long long)(b);                          \
        nf_test_checks++;                                                                  \
        if (nf_a_ != nf_b_) {                                                              \
            nf_test_failures++;                                                            \
            printf("%s:%d: %s == %s failed: %lld != %lld\n", __FILE__, __LINE__, #a, #b,   \
                   nf_a_, nf_b_);                                                          \
        }                                                                                  \
    } while (0)

#define NF_RUN(test)                                                                       \
    do {                                                                                   \
        int nf_before_ = nf_test_failures;                                                 \
        test();                                                                            \
        printf("%s %s\n", nf_test_failures == nf_before_ ? "ok  " : "FAIL", #test);        \
    } while (0)

#define NF_TEST_MAIN_END()                                                                 \
    printf("%d checks, %d failed\n", nf_test_checks, nf_test_failures);                    \
    return nf_test_failures > 255 ? 255 : nf_test_failures

#endif /* NF_TEST_H */
