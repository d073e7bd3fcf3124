"""The service's bundled skill and the worker's imitated demonstration share one DMP config."""

import json

from gpdmp.dmp import DMPConfig
from worker.learn import imitate_demonstration
from worker.sim.model import ASSETS


def test_bundled_skill_dmp_config_is_the_imitated_demonstrations():
    skill = json.loads((ASSETS / "skills" / "ball-in-cup.json").read_text())
    assert DMPConfig.from_dict(skill["dmp"]) == imitate_demonstration().config
