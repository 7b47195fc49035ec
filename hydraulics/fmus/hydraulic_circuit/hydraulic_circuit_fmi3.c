/*
 * Reference FMI 3.0 co-simulation FMU of the whole hydraulic circuit: the FMI 3.0 entry points of the reference
 * FMUs (hydraulic_cylinder/hydraulic_cylinder_fmi3.c) over the circuit's instance logic (circuit_instance.h: one
 * call of the hydraulic core's hc_circuit_step per communication step).  Value reference HC_NVARS is the
 * independent variable time.
 */
#define FMU_INSTANCE_HEADER "circuit_instance.h"
#include "hydraulic_cylinder_fmi3.c"
