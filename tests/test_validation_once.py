"""Defaults and invariants live once, in the objects; the config layer adds the field path.

A config's controller values are checked by building the controller: the component raises
a ParameterError naming its parameter, and the scenario builder prefixes the field.  So a
rule changed in the object changes the config's behaviour, with no second copy to update.
"""

import pytest

import hsmc
from hsmc._errors import ParameterError
from hsmc.control import candidates, controllers


def test_component_errors_name_their_parameter():
    robot = hsmc.TwoLinkPlanar()
    with pytest.raises(ParameterError) as info:
        hsmc.AdaptiveSMC(robot, phi=-1.0)
    assert info.value.name == "phi" and "> 0" in info.value.problem
    with pytest.raises(ParameterError) as info:
        hsmc.CandidateFamily.diagonal(0.0, 1.0, -0.5, p=2, n=2)
    assert info.value.name == "step"


def test_the_config_reports_what_the_object_decides(monkeypatch):
    """Patch the object's rule: the config's error follows, under the config's field name."""
    original = controllers.AdaptiveSMC.__post_init__

    def stricter(self):
        original(self)
        if self.delta[0] > 0.4:
            raise ParameterError("delta", "must be at most 0.4 (a rule of the object only)")

    monkeypatch.setattr(controllers.AdaptiveSMC, "__post_init__", stricter)
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_toml("configs/fig1_alg2.toml")
    assert info.value.field == "controller.delta" and "a rule of the object only" in info.value.problem


def test_a_value_the_object_accepts_is_a_valid_config():
    """K = 0 (no switching term) is valid for the law of eq. (2); the config accepts it too."""
    sc = hsmc.Scenario.from_toml("configs/asmc_theta8.toml").with_overrides({"controller.k": 0.0})
    assert sc.components().controller.k.tolist() == [0.0, 0.0]


def test_candidate_errors_get_the_candidates_prefix(monkeypatch):
    original = candidates.CandidateFamily.__post_init__

    def refuse(self):
        original(self)
        raise ParameterError("phi", "refused by the family")

    monkeypatch.setattr(candidates.CandidateFamily, "__post_init__", refuse)
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_toml("configs/fig1_alg2.toml")
    assert info.value.field == "controller.candidates.phi"
