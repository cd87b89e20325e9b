"""Static code templates of the compiled solver loops (real files, read as text by :mod:`granpde.kernels`)."""
