"""Two-stage learning rate (ILEED warm-up then joint training, Appendix B) as a LeRobot scheduler."""

from dataclasses import dataclass

from lerobot.optim import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR


@LRSchedulerConfig.register_subclass("pacer_two_stage")
@dataclass
class TwoStageSchedulerConfig(LRSchedulerConfig):
    """lr = base lr for the first `switch_step` updates, then base lr * `factor`."""

    switch_step: int = 2000
    factor: float = 0.6
    num_warmup_steps: int | None = None  # required by LRSchedulerConfig; unused

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        switch, factor = self.switch_step, self.factor
        return LambdaLR(optimizer, lambda step: 1.0 if step < switch else factor)
