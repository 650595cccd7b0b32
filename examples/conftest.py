"""Example conftest: load robustcheck's hypothesis profile for slow RL properties.

Copy this next to your own robustness tests. The robustcheck pytest plugin is active
automatically once robustcheck is installed (entry point ``pytest11``).
"""

from robustcheck.strategies import load_profile

load_profile("robustcheck")  # deadline off, a dozen examples, derandomised when CI is set
