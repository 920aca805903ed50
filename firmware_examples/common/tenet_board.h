/* tenet_board.h -- what bench.c needs from a board, implemented once per architecture.
 *
 * QEMU models no pipeline, so with `-icount shift=0` (one guest instruction = 1 ns of virtual
 * time) a timer that runs on the CPU clock counts instructions: the numbers bench.c prints are
 * instructions (QEMU), not cycles of a real chip. */
#ifndef TENET_BOARD_H
#define TENET_BOARD_H

#include <stdint.h>

/* Name of the counter, printed with the results ("systick", "minstret"). */
extern const char tenet_board_counter_name[];

/* Start (or restart) the free-running counter. */
void tenet_board_counter_start(void);

/* Current counter value in counter units; it increases. Differences are taken modulo
 * tenet_board_counter_mask + 1. */
uint32_t tenet_board_counter_read(void);
extern const uint32_t tenet_board_counter_mask;

/* 1 if the counter may have wrapped around since the last call (or since start). */
int tenet_board_counter_wrapped(void);

/* A loop of exactly 2 instructions per iteration, run `loops` (>= 1) times: the calibration
 * that turns counter units into instructions (difference of two lengths, so the call costs
 * cancel). */
void tenet_board_spin(uint32_t loops);

#endif /* TENET_BOARD_H */
