"""Compiled (C, ctypes) per-step hot path of the Exudyn forwarder: hydraulics + servo, penalty contact, tree
kinematics. Sources ``*.c``/``forwarder_native.h``; :mod:`fidelity.exudyn._compiled.build` compiles and loads them."""
