"""The single Gymnasium environment."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from ._common import RENDER_MODES, NativeFace


class TrainCollisionEnv(NativeFace, gym.Env):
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

    ``Box(-100, 100, (m,), float32)``, every entry normalised to order one (and saturating at
    ±100, far beyond what a valid episode reaches). With ``N``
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
    | N        | acceleration (``observe_accel``)   | ÷ 10 g, signed, mean over the last step       |

    ``env.unwrapped.obs_names`` lists every entry.

    ## Rewards

    ``r_t = −(P_t − P_{t−1}) / g`` where ``P_t`` is the running peak, over all carriages, of the
    control-step mean deceleration ``|Δv|/Δt`` (masses a scenario's vehicle marks ``crush_zone``
    left out: the peak is the survival spaces'). The rewards telescope: the undiscounted return is
    ``−info["peak_decel_g"]`` up to the float32 rounding of each reward (within 1e-5 g), and
    ``info["peak_decel_g"]`` is the peak itself. Optional terms, off by default: ``reward_runout`` × metres the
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
    | ``observe_accel`` | ``False``       | append each carriage's acceleration to the observation |
    | ``render_mode``   | ``None``        | ``"rgb_array"`` for display-free frames (no ``"human"``) |
    | ``num_threads``   | ``None``        | no effect: an integer >= 0, accepted so that the vector keywords pass through ``make_vec`` |

    Every default is the core's (``crash_env._core.env_defaults(action_mode)`` lists them);
    passing ``None`` means the default. A bad value raises a ``ValueError`` subclass
    (``crash_env.EnvConfigError``, ``ScenarioError``, ``ActionError``) naming the field, the value
    and the allowed range (``.field``, ``.value``, ``.allowed``).

    ``gymnasium.make("crash_env/TrainCollision-v0", **kwargs)`` passes them through.
    ``num_threads`` belongs to the native vector envs; a single env steps on the calling thread,
    but accepts (and checks) the keyword so that ``gymnasium.make_vec(...,
    vectorization_mode="sync" or "async", num_threads=...)``, which hands its keywords to every
    single env, takes the same keywords as the native vector env.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 100}

    def __init__(
        self,
        scenario: Any = None,
        action_mode: str | None = None,
        speed_range_kmh: tuple[float, float] | None = None,
        gap_range_m: tuple[float, float] | None = None,
        control_dt: float | None = None,
        max_time: float | None = None,
        reward_runout: float | None = None,
        reward_jerk: float | None = None,
        observe_accel: bool | None = None,
        render_mode: str | None = None,
        num_threads: int | None = None,
    ):
        kwargs = dict(
            scenario=scenario,
            action_mode=action_mode,
            speed_range_kmh=speed_range_kmh,
            gap_range_m=gap_range_m,
            control_dt=control_dt,
            max_time=max_time,
            reward_runout=reward_runout,
            reward_jerk=reward_jerk,
            observe_accel=observe_accel,
        )
        # One env steps on the calling thread; num_threads is accepted (and checked by the core)
        # so that the vector envs' keywords work here too.
        self._build(kwargs, num_threads=num_threads, autoreset="disabled", single=True, render_mode=render_mode)
        self.action_space, self.observation_space = self._spaces()
        # Frames follow the control step, so a recorded video plays in real time.
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.core.control_dt)}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; returns ``(observation, info)``.

        ``seed`` (an integer in [0, 2**64)) reseeds the episode generator: the same seed gives
        the same episode. ``options``: ``{"speed_kmh": v, "gap_m": d}`` fixes the striking
        train's speed (km/h, at most 1000) or the gap at the contacts (m) instead of drawing
        them. Nothing changes when an argument is rejected.
        """
        with self.core:  # one call to other threads (see BatchEnv.__enter__)
            self.core.reset(self._obs, seed=seed, options=options)
            super().reset(seed=None if seed is None else int(seed))
            return self._obs[0].copy(), self.core.info(0)

    def step(self, action):
        """Advance one control step; returns ``(observation, reward, terminated, truncated, info)``.

        ``action``: shape ``(n,)``, values in [-1, 1] (finite values beyond are clipped; NaN or
        inf raise ``ActionError`` and leave the state as it was). See the class docstring for
        what the entries command, the reward and the episode end.
        """
        with self.core:  # the step and the copies out of its buffers: one call to other threads
            self._step_core(action)
            return (
                self._obs[0].copy(),
                float(self._rew[0]),
                bool(self._term[0]),
                bool(self._trunc[0]),
                self.core.info(0),
            )

    def state(self) -> dict[str, Any]:
        """Physical state: x, v, a, brake per carriage; deflection, force, damping per interface; time."""
        return self.core.state(0)

    def render(self):
        """An ``rgb_array`` frame (``render_mode="rgb_array"``), else ``None``."""
        if self.render_mode != "rgb_array":
            return None
        return self._frame()
