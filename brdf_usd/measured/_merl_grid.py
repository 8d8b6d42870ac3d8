"""The MERL grid's resolution (bins of theta_h, theta_d, phi_d), one home for the format
(:mod:`brdf_usd.measured.merl`) and its numba lookup kernel (:mod:`._merl_kernels`), which
compiles them in as constants: this module is among the kernel sources whose digest stamps
the kernel cache (:mod:`brdf_usd._kernel_cache`), so a change here recompiles the kernel.
"""

RES_TH, RES_TD, RES_PD = 90, 90, 180
