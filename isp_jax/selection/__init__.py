"""Choosing and validating TPOINT models out of sample, in the inference layer: the
automatic term selection scored by leave-one-star-out RMS
(:mod:`~isp_jax.selection.selection`, ``--terms stepwise``), the regularised sky model
(:mod:`~isp_jax.selection.sky_model`, ``--terms smooth``), the staged FDR selection
(:mod:`~isp_jax.selection.fdr`, ``--terms fdr``), the choice among them scored by nested
leave-one-out (:mod:`~isp_jax.selection.choice`, :mod:`~isp_jax.selection.model_plan`,
``--terms auto``), what ``isp-jax fit`` does with
a pointing run before and after the fit (:mod:`~isp_jax.selection.auto`: masks,
selection, outlier flags) and several nights, pooled and validated night by night
(:mod:`~isp_jax.selection.nights`, ``isp-jax validate``).
"""
