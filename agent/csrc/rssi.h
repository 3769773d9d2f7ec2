/*
 * The RSSI of each neighbour's packets over a window of ticks, in plain C99 over
 * caller-owned buffers.
 *
 * Written as the Crazyflie's firmware would run it: no allocation, no globals; the
 * tracker's state and the queue of the packets it keeps belong to the caller. The Python
 * binding (agent/csrc/rssi_module.c, agent/neighbours.py) only hands it each packet's
 * sender byte and RSSI.
 */
#ifndef NANOSWARM_RSSI_H
#define NANOSWARM_RSSI_H

#include <stdint.h>

/* a packet's sender is its second byte */
#define NS_RSSI_SENDERS 256

/* One packet kept: the tick it came in, its sender and its RSSI [dBm]. */
typedef struct {
    int64_t tick;
    int32_t sender;
    int32_t dbm;
} ns_rssi_packet;

/*
 * The tracker: each sender's RSSI summed over its kept packets and their count, the
 * senders in the order first heard, and the queue of kept packets, oldest first:
 * `queue[(head + k) % cap]` for k < `len` (the caller's array of `cap` packets).
 */
typedef struct {
    int64_t sum[NS_RSSI_SENDERS];
    int32_t count[NS_RSSI_SENDERS];
    int32_t order[NS_RSSI_SENDERS];
    uint8_t heard[NS_RSSI_SENDERS];
    int32_t n_heard;
    int32_t head, len, cap;
} ns_rssi;

/* An empty tracker over a queue of `cap` packets (cap >= 1). */
void ns_rssi_init(ns_rssi *t, int32_t cap);

/* Drop the kept packets of ticks <= `oldest_gone` (ticks come in non-decreasing order). */
void ns_rssi_expire(ns_rssi *t, const ns_rssi_packet *queue, int64_t oldest_gone);

/* Keep a packet of `sender` (0 ... 255) at `dbm` heard at `tick`; with the queue full,
 * its oldest packet goes first. */
void ns_rssi_add(ns_rssi *t, ns_rssi_packet *queue, int32_t sender, int32_t dbm, int64_t tick);

/*
 * The senders with at least `min_packets` kept packets whose mean RSSI is at least
 * `near_dbm`, in the order first heard: their ids into `senders` and means into `means`
 * (NS_RSSI_SENDERS each at most). Returns how many.
 */
int32_t ns_rssi_near(const ns_rssi *t, int32_t min_packets, double near_dbm, int32_t *senders,
                     double *means);

#endif
