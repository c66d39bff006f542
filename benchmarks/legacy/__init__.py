"""A frozen copy of the previous compiled loop (two-link arm only), for speed ratios.

``_kernels.py`` is ``src/hsmc/_kernels.py`` of commit 45cae70, byte for byte: the
two-link-only ``run_twolink`` loop as it was before the restructuring into
``hsmc.models`` / ``hsmc.control`` / ``hsmc.sim``.  ``fastpath.py`` is that commit's
``src/hsmc/fastpath.py`` with its imports pointed at today's public classes (the objects
the old code read have moved; what it reads from them is unchanged).  ``hsmc bench``
runs both loops on the same Fig. 3 scenario and checks they give the same trajectory.

Nothing here is part of the package; do not edit ``_kernels.py`` (it is the baseline).
"""
