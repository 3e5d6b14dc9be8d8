"""``DogzillaGait-v1``'s reward and termination rule (thesis eqs. 32-34, falling never pays).

The rule is documented in the env's Rewards and Episode End sections; here it is code:
the weighted terms of one cycle, the worst cost W one cycle can take, and the charge of a
cycle that ends the episode. It is mixed into the env and reads the env's weights and
clips (the keyword arguments of the same names), so each setting exists once.
"""

from __future__ import annotations

from typing import Dict, Optional, Tuple

from dogzilla_gait.envs import realism
from dogzilla_gait.envs.base import ended_terms
from dogzilla_gait.envs.gait_rollout import CycleMetrics
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.gait import GaitParams

REWARD_TERMS: Tuple[str, ...] = ("velocity", "stability", "realism", "fall", "termination")


class CycleReward:
    """The reward terms of a cycle, from the env's settings (see DogzillaGaitEnv)."""

    # Set by the env's __init__ and reset (the keywords of the same names).
    velocity_weight: float
    stability_weight: float
    realism_weight: float
    fall_penalty: float
    stability_ref_m: float
    margin_floor_m: float
    margin_ceiling_m: float
    speed_error_clip_mps: float
    realism_cost_clip: float
    realism_limits: realism.RealismLimits
    worst_margin_error_m: float
    max_cycles: int
    target_speed: float
    base_params: GaitParams
    _cycle: int

    def check_reward_settings(self) -> None:
        """Refuse realism settings that would break the rule (W must bound a cycle); the
        margin and speed clips are checked with the settings both envs share
        (:class:`~dogzilla_gait.envs.base.CoreSettings`).

        Raises:
            ConfigError: a negative realism weight or a realism clip that is not positive.
        """
        if not (self.realism_weight >= 0.0 and self.realism_cost_clip > 0.0):
            raise ConfigError(
                f"realism_weight {self.realism_weight} must be >= 0 and realism_cost_clip "
                f"{self.realism_cost_clip} > 0",
                "use e.g. realism_weight 5 and realism_cost_clip 3",
            )

    @property
    def worst_velocity_cost(self) -> float:
        """The largest velocity term one cycle can cost, w_v·speed_error_clip_mps²."""
        return self.velocity_weight * self.speed_error_clip_mps**2

    @property
    def worst_stability_cost(self) -> float:
        """The largest stability term one cycle can cost (margin clipped into its range)."""
        return self.stability_weight * self.worst_margin_error_m**2

    @property
    def worst_realism_cost(self) -> float:
        """The largest realism term one cycle can cost, w_r·realism_cost_clip."""
        return self.realism_weight * self.realism_cost_clip

    @property
    def worst_cycle_cost(self) -> float:
        """W: the most one cycle can cost without falling (see Rewards)."""
        return self.worst_velocity_cost + self.worst_stability_cost + self.worst_realism_cost

    def reward_terms(
        self,
        metrics: Optional[CycleMetrics],
        ended: bool,
        params: Optional[GaitParams] = None,
    ) -> Dict[str, float]:
        """The weighted reward terms of one cycle (thesis eqs. 32-34); reward = their sum.

        ``ended`` (a fall, or ``metrics`` None after an unstable simulation) charges the
        cycle at its worst, the fall penalty, and the cycles it cuts off (see Rewards).
        ``params`` (the cycle's gait) gives the kinematic speed the realism term needs.
        """
        if ended or metrics is None:
            worst = {
                "velocity": self.worst_velocity_cost,
                "stability": self.worst_stability_cost,
                "realism": self.worst_realism_cost,
            }
            return ended_terms(worst, self.fall_penalty, self.max_cycles - self._cycle)
        realism_cost = 0.0
        if self.realism_weight > 0.0:
            realism_cost = self._cost_realism(metrics, params or self.base_params)
        return {
            "velocity": -self.velocity_weight * self._cost_velocity(metrics),
            "stability": -self.stability_weight * self._cost_stability(metrics),
            "realism": -self.realism_weight * realism_cost,
            "fall": 0.0,
            "termination": 0.0,
        }

    def _cost_velocity(self, metrics: CycleMetrics) -> float:
        """δv² with δv = V_ref - V_average (thesis eq. 33) clipped to the bound, (m/s)²."""
        clip = self.speed_error_clip_mps
        return min(max(self.target_speed - metrics.speed_mps, -clip), clip) ** 2

    def _cost_stability(self, metrics: CycleMetrics) -> float:
        """δs² with δs = S_ref - S_average, S clipped per step (thesis eq. 34), m²."""
        return (self.stability_ref_m - metrics.margin_mean_clipped_m) ** 2

    def _cost_realism(self, metrics: CycleMetrics, params: GaitParams) -> float:
        """The realism gate's cost of one cycle (dimensionless, 0 when realistic), clipped
        to ``realism_cost_clip`` so that it cannot outgrow the worst cycle cost W."""
        measured = {
            realism.SPEED_KEY: metrics.speed_mps,
            realism.KINEMATIC_KEY: params.kinematic_speed_mps,
            realism.SLIP_KEY: metrics.contact_slip_mm,
        }
        return min(realism.cost(measured, self.realism_limits), self.realism_cost_clip)
