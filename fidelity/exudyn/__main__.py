"""``python -m fidelity.exudyn``: run the oracle or a policy in the Exudyn model
(see :func:`fidelity.exudyn.env.main`)."""

from fidelity.exudyn.env import main

main()
