"""Low- and high-fidelity simulation of the trailer forwarder and the log-loading task.

One machine spec (:mod:`fidelity.spec`) generates the MuJoCo model (:mod:`fidelity.mjcf`) and, later, the
Exudyn model; one task definition (:mod:`fidelity.task`) computes observation, reward and success for
every fidelity.
"""
