"""The environment variables that set a BLAS library's thread count (OpenBLAS's, MKL's,
an OpenMP build's), each read once, when the library loads: set them before numpy is
imported, in the process or for the processes it starts."""
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
