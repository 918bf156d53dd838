import os

import morphjax  # noqa: F401  (float64)

# No persistent compilation cache: on jaxlib 0.10 (CPU) serialising some of the solver's executables into it
# aborted the test process. Compiled functions are still shared between the tests of the one process.
os.environ.pop("MORPHJAX_CACHE", None)
