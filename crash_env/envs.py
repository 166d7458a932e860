"""The single Gymnasium environment."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ._common import check_actions, check_seed, make_core, parse_reset_options, spaces_of


class TrainCollisionEnv(gym.Env):
    """Make a rear-end train collision survivable by braking and semi-active coupler damping.

    ## Description

    A striking train runs into a train standing ahead of it. Carriages are lumped masses joined
    by couplers (spring, damper, stroke, end stop) inside each train; a unilateral crash absorber
    (damper, 1 m stroke, end stop) sits at the contact between the trains. Every carriage feels
    Coulomb stick-slip friction on its weight (or Davis rolling resistance) and, if commanded,
    its brake. A Rust core integrates the model at 1 ms substeps; the agent acts every
    ``control_dt`` (10 ms). The episode starts with a short approach before contact, so the first
    actions can set the dampers before the impact; in braking modes the initial gap is long
    enough for braking to matter. The goal is to keep the **peak deceleration** that any
    passenger feels as low as possible, without running the absorbers into their end stops.

    ## Action Space

    ``Box(-1, 1, (n,), float32)``. Out-of-range values are clipped; NaN/inf raise ``ValueError``.

    | mode        | entries                                                                    |
    |-------------|----------------------------------------------------------------------------|
    | ``damping`` | one per semi-active interface: ``a`` maps log-scale onto ``[c_min, c_max]``, ``c = c_min·(c_max/c_min)^((a+1)/2)`` |
    | ``braking`` | one per train: brake command ``u = (a+1)/2`` in [0, 1], applied through the brake's build-up lag |
    | ``both``    | the damping entries, then the braking entries                              |

    With the default scenario ``default-2v2`` the damping mode has 3 entries (coupler of the
    striking train, the contact, coupler of the struck train) and braking has 2.

    ## Observation Space

    ``Box(-inf, inf, (m,), float32)``, every entry normalised to order one. With ``N``
    carriages, ``J`` interfaces, ``S`` semi-active interfaces, ``T`` trains and ``C`` contacts
    (``default-2v2``: N=4, J=3, S=3, T=2, C=1, m=18):

    | entries  | observation                        | scale                                         |
    |----------|------------------------------------|-----------------------------------------------|
    | N        | carriage velocity                  | ÷ top of ``speed_range_kmh`` (m/s)            |
    | J        | interface deflection (+ compressed)| ÷ stroke (1 m if unlimited)                   |
    | J        | interface closing rate             | ÷ top of ``speed_range_kmh`` (m/s)            |
    | S        | current damping                    | log-normalised to [−1, 1] over its range      |
    | T        | brake application (train mean)     | [0, 1]                                        |
    | C        | open gap before impact             | ÷ max(top of ``gap_range_m``, 1 m)            |
    | 1        | running peak deceleration          | ÷ 10 g                                        |
    | 1        | time                               | ÷ ``max_time``                                |

    ``env.unwrapped.obs_names`` lists every entry.

    ## Rewards

    ``r_t = −(P_t − P_{t−1}) / g`` where ``P_t`` is the running peak, over all carriages, of the
    control-step mean deceleration ``|Δv|/Δt``. The undiscounted return is therefore exactly
    ``−info["peak_decel_g"]``. Optional terms, off by default: ``reward_runout`` × metres the
    centre of mass travels after impact, ``reward_jerk`` × change in any carriage's acceleration
    between control steps (g); both subtracted.

    ## Starting State

    The striking train (``trains[0]``) moves at a speed drawn uniformly from ``speed_range_kmh``
    (default 20–60 km/h); the trains ahead stand still at their scenario speeds. The gap at every
    contact is drawn uniformly from ``gap_range_m`` (default 0.5 m with damping only, 5–30 m in
    braking modes). Dampers start at their passive setting, brakes released.
    ``reset(options={"speed_kmh": v, "gap_m": d})`` fixes either. The same seed gives the same
    episode.

    ## Episode End

    * ``terminated``: every carriage is at rest, or the collision is over (contact made, every
      contact either separating (opening and transmitting no force) or settled (closing rate below
      0.05 m/s in magnitude), every coupler's closing rate below 0.05 m/s in magnitude,
      and no carriage decelerating at more than half the peak).
    * ``truncated``: ``max_time`` reached (default 3 s with damping only, 8 s with braking).

    ``info`` carries ``peak_decel_g``, ``impact_speed_kmh``, ``speed_kmh``, ``gap_m``,
    ``stroke_used`` (fraction per interface), ``max_deflection_m``, ``end_stop_hit``,
    ``impacted``, ``runout_m``, ``time`` and ``energy`` (the ledger: kinetic, spring, damper,
    friction, brake, initial, balance_error, relative_error; J).

    ## Arguments

    | argument          | default         | meaning                                               |
    |-------------------|-----------------|-------------------------------------------------------|
    | ``scenario``      | ``"default-2v2"`` | preset name, scenario file, dict or ``Scenario``    |
    | ``action_mode``   | ``"damping"``   | ``"damping"``, ``"braking"`` or ``"both"``            |
    | ``speed_range_kmh`` | ``(20, 60)``  | initial speed range of the striking train, km/h       |
    | ``gap_range_m``   | mode-dependent  | initial gap range at the contacts, m                  |
    | ``control_dt``    | ``0.01``        | control step, s (a whole multiple of the substep)     |
    | ``max_time``      | mode-dependent  | time limit, s                                         |
    | ``reward_runout`` | ``0``           | weight of the run-out term, per m                     |
    | ``reward_jerk``   | ``0``           | weight of the jerk term, per g                        |
    | ``render_mode``   | ``None``        | ``"rgb_array"`` for display-free frames               |

    ``gymnasium.make("crash_env/TrainCollision-v0", **kwargs)`` passes them through.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        scenario: Any = "default-2v2",
        action_mode: str = "damping",
        speed_range_kmh: tuple[float, float] = (20.0, 60.0),
        gap_range_m: tuple[float, float] | None = None,
        control_dt: float = 0.01,
        max_time: float | None = None,
        reward_runout: float = 0.0,
        reward_jerk: float = 0.0,
        render_mode: str | None = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: must be None or 'rgb_array'")
        self._kwargs = dict(
            scenario=scenario,
            action_mode=action_mode,
            speed_range_kmh=speed_range_kmh,
            gap_range_m=gap_range_m,
            control_dt=control_dt,
            max_time=max_time,
            reward_runout=reward_runout,
            reward_jerk=reward_jerk,
        )
        self.core = make_core(**self._kwargs, num_envs=1, num_threads=1, autoreset=False)
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.action_space, self.observation_space = spaces_of(self.core)
        self.obs_names: list[str] = list(self.core.obs_names)
        self.action_names: list[str] = list(self.core.action_names)
        d = self.core.obs_dim
        self._obs = np.zeros((1, d), dtype=np.float32)
        self._final = np.zeros((1, d), dtype=np.float32)
        self._rew = np.zeros(1, dtype=np.float32)
        self._term = np.zeros(1, dtype=bool)
        self._trunc = np.zeros(1, dtype=bool)
        self._renderer = None

    # Pickling (SubprocVecEnv, checkpoints, deepcopy) rebuilds the env from its arguments and
    # restores the native state exactly.
    def __getstate__(self):
        return {"kwargs": self._kwargs, "render_mode": self.render_mode, "core_state": self.core.snapshot()}

    def __setstate__(self, state):
        self.__init__(**state["kwargs"], render_mode=state["render_mode"])
        self.core.restore(state["core_state"])

    def passive_action(self) -> np.ndarray:
        """The action that holds every damper at its passive (seed) setting, brakes released."""
        a = -np.ones(self.action_space.shape, dtype=np.float32)
        if self.core.action_mode in ("damping", "both"):
            passive = self.core.passive_damping
            for k, j in enumerate(self.scenario.semi_active_interfaces):
                a[k] = self.core.action_of_damping(j, passive[j])
        return a

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # Check everything before anything is touched: a rejected reset leaves the episode as it was.
        seeds = [] if seed is None else [check_seed(seed)]
        kw = parse_reset_options(options)
        super().reset(seed=seed)
        self.core.reset(self._obs, seeds=seeds, **kw)
        return self._obs[0].copy(), self.core.info(0)

    def step(self, action):
        a = check_actions(action, self.action_space.shape).reshape(1, -1)
        self.core.step(a, self._obs, self._rew, self._term, self._trunc, self._final)
        return (
            self._obs[0].copy(),
            float(self._rew[0]),
            bool(self._term[0]),
            bool(self._trunc[0]),
            self.core.info(0),
        )

    def state(self) -> dict[str, Any]:
        """Physical state: x, v, a per carriage; deflection, force, damping per interface; time."""
        return self.core.state(0)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_env

        return render_env(self)
