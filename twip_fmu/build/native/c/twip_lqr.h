/* The native LQR controller FMU: the variable table's C form and the FMU state.

   twip_lqr_table.h and twip_lqr_table.c are generated from
   twip_fmu/model/controller_variables.py (twip_fmu/build/native/controller.py): value references,
   names, types, causalities, ranges and the build's start values (the LQR design's gains). This
   header only declares their shape; twip_lqr_fmi2.c is the FMI 2.0 adapter. */
#ifndef TWIP_LQR_H
#define TWIP_LQR_H

#include "twip_lqr_table.h"

typedef enum { LQR_PARAMETER, LQR_INPUT, LQR_OUTPUT } lqr_causality;
typedef enum { LQR_REAL, LQR_BOOLEAN } lqr_type;

typedef struct {
    const char *name;
    lqr_causality causality;
    lqr_type type;
    double start;
    int has_min, min_exclusive, has_max;
    double min, max;
    const char *unit;
} lqr_variable;

extern const lqr_variable lqr_variables[LQR_N_VARIABLES];

#endif
