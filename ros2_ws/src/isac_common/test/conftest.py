"""Hypothesis profiles of the fuzz tests (test_fuzz.py): ``fast`` (the default, what `make test`
and CI run: 100 examples per test) and ``deep`` (10,000 examples per test, run by hand:
``HYPOTHESIS_PROFILE=deep ./isac exec python -m pytest ros2_ws/src/isac_common/test/test_fuzz.py``).
Loaded before the test modules are imported, so their ``settings(...)`` inherit the profile's
example count."""
import os

from hypothesis import HealthCheck, settings

PROFILES = {'fast': 100, 'deep': 10_000}

for _name, _examples in PROFILES.items():
    settings.register_profile(_name, max_examples=_examples, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

_chosen = os.environ.get('HYPOTHESIS_PROFILE', 'fast')
if _chosen not in PROFILES:
    raise ValueError(f'HYPOTHESIS_PROFILE must be one of {", ".join(PROFILES)}, not {_chosen!r}')
settings.load_profile(_chosen)
