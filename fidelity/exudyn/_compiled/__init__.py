"""Compiled (C, ctypes) per-step hot path of the Exudyn forwarder: actuation (kinematics + servo layer around the
hydraulic core ``hydraulics/_core/core.c``), penalty contact, tree kinematics. Sources ``*.c``/``forwarder_compiled.h``
and the core; :mod:`fidelity.exudyn._compiled.build` compiles and loads them."""
