/*
 * Reference FMI 2.0 co-simulation FMU of the whole hydraulic circuit: the FMI 2.0 entry points of the reference
 * FMUs (hydraulic_cylinder/hydraulic_cylinder.c) over the circuit's instance logic (circuit_instance.h: one call
 * of the hydraulic core's hc_circuit_step per communication step).
 */
#define FMU_INSTANCE_HEADER "circuit_instance.h"
#include "hydraulic_cylinder.c"
