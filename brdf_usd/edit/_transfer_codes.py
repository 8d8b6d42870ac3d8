"""The transfers' names and numeric codes (:mod:`brdf_usd.edit.transfer`), one home for the
transfer module and the numba kernels, which compile the codes in as constants (this module is
among the kernel sources whose digest stamps the kernel cache, :mod:`brdf_usd._kernel_cache`).
The shaders use the same codes (``transfer_code``)."""

#: The transfers, in the order of their numeric codes in the kernels and shaders.
TRANSFERS = ("additive", "ratio", "auto")
ADDITIVE, RATIO, AUTO = 0, 1, 2
