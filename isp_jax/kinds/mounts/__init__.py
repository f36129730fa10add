"""The kinematic kind's data of each mount: its chain's default free terms and their
first-order TPOINT mapping (:mod:`~isp_jax.kinds.mounts.altaz`,
:mod:`~isp_jax.kinds.mounts.equat`), looked up by mount name in
:func:`isp_jax.kinds.kinematic.mount_model`.
"""
