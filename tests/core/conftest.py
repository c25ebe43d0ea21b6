"""Settings for the core tests.

Hypothesis (test_fitting_robust.py, test_fuzz_readers.py) runs derandomised and without the
example database by default, so that a failure on one machine is the same failure on every
machine and in CI, and a run never depends on what an earlier run stored in ``.hypothesis/``
(issue 10). ``HYPOTHESIS_PROFILE=explore`` searches with fresh random examples and the database,
for looking for new failures locally; a failure there prints the ``@reproduce_failure`` blob.
"""
import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("explore", derandomize=False, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
