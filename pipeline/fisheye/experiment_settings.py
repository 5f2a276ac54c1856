"""The settings of estimator B's experiment (:mod:`pipeline.fisheye.experiment`): ablation rows, paper figures."""

from __future__ import annotations

import dataclasses

from pipeline.fisheye.losses import LossWeights

#: The paper's figures (modified xR-EgoPose with random distortion, ResNet-50, full data).
PAPER_MPJPE_MM = {"paper": 67.7, "no_ac": 78.6}


@dataclasses.dataclass(frozen=True)
class Setting:
    """One row of the ablation: the auto-calibration loss and the share of 3D labels."""

    name: str
    description: str
    lambda_ac: float = 50.0
    ac_kind: str = "l1"
    fraction_3d: float = 1.0
    pretrain: str = "ac"

    def loss(self, base: LossWeights) -> LossWeights:
        """``base`` with this setting's L_ac weight and kind."""
        return dataclasses.replace(base, lambda_ac=self.lambda_ac, ac_kind=self.ac_kind)


#: The paper's three ablations around its default ("paper": L_ac as L1, all 3D labels). ``pretrain``
#: names the mocap pre-training each starts from (:data:`PRETRAININGS`): mocap pairs always carry 3D,
#: so the 80 % setting applies to the rendered images; the L2 setting switches L_ac's kind on images.
SETTINGS: tuple[Setting, ...] = (
    Setting("paper", "L_3D + L_ac (L1), all 3D labels (paper default)"),
    Setting("no_ac", "without L_ac (L_3D only)", lambda_ac=0.0, pretrain="no_ac"),
    Setting("ac_l2", "L_ac as L2 instead of L1", ac_kind="l2"),
    Setting("frac80", "3D labels on 80 % of the samples, L_ac supervises the rest", fraction_3d=0.8),
)

#: Mocap pre-trainings: with L_ac (L1, paper weight) and without it (the calibration branch then
#: learns nothing before the image stage, as in the paper's ablation).
PRETRAININGS: dict[str, Setting] = {
    "ac": Setting("ac", "mocap pre-training with L_3D + L_ac (L1)"),
    "no_ac": Setting("no_ac", "mocap pre-training with L_3D only", lambda_ac=0.0),
}
