"""The service's bundled skill and the worker's imitated demonstration share one DMP config."""

import json

from gpdmp import assets
from gpdmp.dmp import DMPConfig
from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration


def test_bundled_skill_dmp_config_is_the_imitated_demonstrations():
    skill = json.loads(assets.path("skills", "ball-in-cup.json").read_text())
    assert DMPConfig.from_dict(skill["dmp"]) == imitate_demonstration().config
