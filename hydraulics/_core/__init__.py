"""The hydraulic core: the one implementation of the valve/chamber/pump/actuator physics (``core.c``, C99) and
its ctypes binding (:mod:`hydraulics._core.binding`); :mod:`hydraulics._core.builder` compiles it at first use."""
