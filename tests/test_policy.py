"""`policy.choose_run`: which run of a run directory `load_policy` and `evaluate` load."""

import re
from types import SimpleNamespace

import pytest

from std3_jax.errors import ConfigError
from std3_jax.policy import choose_run

TWO = SimpleNamespace(labels=("td3", "std3_c_fix"), seeds=(3, 4))
ONE = SimpleNamespace(labels=("std3_s_lin[lin_max_weight=0.4]",), seeds=(0, 1))


def test_defaults_are_the_only_variant_and_the_first_seed():
    assert choose_run(ONE, None, None) == ("std3_s_lin[lin_max_weight=0.4]", 0)
    assert choose_run(TWO, "std3_c_fix", None) == ("std3_c_fix", 3)
    assert choose_run(TWO, "td3", 4) == ("td3", 4)


@pytest.mark.parametrize(
    "variant, seed, message",
    [
        (None, 3, "several variants; pass --variant (variant= in Python), one of: td3, std3_c_fix"),
        ("std3_s_lin", 3, "no variant 'std3_s_lin' in the run; it has: td3, std3_c_fix"),
        ("td3", 0, "no seed 0 in the run; its seeds are [3, 4]"),
        ("td3", "3", "seed must be an integer, got '3' (str); its seeds are [3, 4]"),
    ],
)
def test_a_choice_the_run_lacks_lists_what_it_has(variant, seed, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        choose_run(TWO, variant, seed)
