/* The RSSI tracker's kernels: see rssi.h. */
#include "rssi.h"

#include <string.h>

void ns_rssi_init(ns_rssi *t, int32_t cap)
{
    memset(t, 0, sizeof *t);
    t->cap = cap;
}

static void drop_oldest(ns_rssi *t, const ns_rssi_packet *queue)
{
    const ns_rssi_packet *p = &queue[t->head];
    t->sum[p->sender] -= p->dbm;
    t->count[p->sender] -= 1;
    t->head = t->head + 1 == t->cap ? 0 : t->head + 1;
    t->len -= 1;
}

void ns_rssi_expire(ns_rssi *t, const ns_rssi_packet *queue, int64_t oldest_gone)
{
    while (t->len > 0 && queue[t->head].tick <= oldest_gone)
        drop_oldest(t, queue);
}

void ns_rssi_add(ns_rssi *t, ns_rssi_packet *queue, int32_t sender, int32_t dbm, int64_t tick)
{
    if (t->len == t->cap)
        drop_oldest(t, queue);
    if (!t->heard[sender]) {
        t->heard[sender] = 1;
        t->order[t->n_heard++] = sender;
    }
    int32_t at = t->head + t->len;
    at = at >= t->cap ? at - t->cap : at;
    queue[at].tick = tick;
    queue[at].sender = sender;
    queue[at].dbm = dbm;
    t->len += 1;
    t->sum[sender] += dbm;
    t->count[sender] += 1;
}

int32_t ns_rssi_near(const ns_rssi *t, int32_t min_packets, double near_dbm, int32_t *senders,
                     double *means)
{
    int32_t n = 0;
    for (int32_t k = 0; k < t->n_heard; k++) {
        const int32_t j = t->order[k];
        if (t->count[j] < min_packets || t->count[j] < 1)
            continue;
        const double mean = (double)t->sum[j] / (double)t->count[j];
        if (mean >= near_dbm) {
            senders[n] = j;
            means[n] = mean;
            n++;
        }
    }
    return n;
}
