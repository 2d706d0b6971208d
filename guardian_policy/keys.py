"""Every TensorDict key the package's modules read and write, in one place.

The modules that read or write a key import it from here; their own docstrings table what
each key holds for them. Batch dimensions ``*B`` (and ``T`` in recurrent mode) lead.

===========================  ===========================  ==========================================
constant                     key                          what
===========================  ===========================  ==========================================
``OBSERVATION_KEY``          ``"observation"``            the image a guardian reads, (C, H, W)
``ENV_STATE_KEY``            ``"state"``                  the env's state vector (also the envs'
                                                          Dict entry of it), (S,)
``RECURRENT_STATE_KEY``      ``"recurrent_state"``        a network's recurrent state, (S,)
``IS_INIT_KEY``              ``"is_init"``                True on an episode's first step, (1,)
``DT_KEY``                   ``"dt"``                     seconds since the last step, (1,)
``ACTION_KEY``               ``"action"``                 the action (the guardian's, or the
                                                          shared-autonomy policy's applied one)
``SALIENCY_KEY``             ``"saliency"``               the guardian's VisualBackProp map, (H, W)
``CENTER_KEY``               ``"attention_center"``       the saliency's weighted center ``d_G``, (2,)
``PILOT_ACTION_KEY``         ``"pilot_action"``           the pilot's command ``u_R``
``PILOT_GAZE_KEY``           ``"pilot_gaze"``             gaze sample (x, y, valid), (3,)
``PILOT_GAZE_AGE_KEY``       ``"pilot_gaze_age"``         the gaze sample's age (s), ()
``PILOT_CENTER_KEY``         ``"pilot_attention_center"`` the pilot's attention center ``d_R``, (2,)
``PILOT_VALID_KEY``          ``"pilot_attention_valid"``  whether ``d_R`` is known, () bool
``PILOT_AGE_KEY``            ``"pilot_attention_age"``    the age of ``d_R``'s sample (s), ()
``PILOT_STATE_KEY``          ``"pilot_recurrent_state"``  the pilot model ``f_R``'s recurrent state
``PILOT_SALIENCY_KEY``       ``"pilot_saliency"``         ``f_R``'s saliency map, (H, W)
``GUARDIAN_ACTION_KEY``      ``"guardian_action"``        what the guardian proposed, ``u_G``
``INTERVENTION_KEY``         ``"intervention"``           ``I`` in [0, 1], ()
``DISTANCE_KEY``             ``"attention_distance"``     ``||d_R - d_G||`` (NaN: unknown), ()
``FALLBACK_KEY``             ``"pilot_fallback"``         ``u_R`` was unusable, () bool
``GUARDIAN_FALLBACK_KEY``    ``"guardian_fallback"``      ``u_G`` was unusable, () bool
``REASON_KEY``               ``"switch_reason"``          why ``I`` (``SwitchReason`` code), () int64
``QP_STATUS_KEY``            ``"qp_status"``              the cooperative QP's status fields
``QP_STATE_KEY``             ``"qp_state"``               ``x0`` of a model-based QP, (n,)
``SWITCH_CARRY_PREFIX``      ``"switch_"``                + a name of the switch's carry, (1,)
``GATE_CARRY_PREFIX``        ``"gate_"``                  + a name of a baseline gate's carry, (1,)
===========================  ===========================  ==========================================

The next step's states go under ``("next", key)``, as TorchRL's recurrent modules write them.
The envs' own observation entries (``"raycast"``, ``"image"``) are facts of each env and live
in its :class:`~guardian_policy.envs.EnvSpec` (``image_key``).
"""

OBSERVATION_KEY = "observation"
ENV_STATE_KEY = "state"
RECURRENT_STATE_KEY = "recurrent_state"
IS_INIT_KEY = "is_init"
DT_KEY = "dt"
ACTION_KEY = "action"
SALIENCY_KEY = "saliency"
CENTER_KEY = "attention_center"

PILOT_ACTION_KEY = "pilot_action"
PILOT_GAZE_KEY = "pilot_gaze"
PILOT_GAZE_AGE_KEY = "pilot_gaze_age"
PILOT_CENTER_KEY = "pilot_attention_center"
PILOT_VALID_KEY = "pilot_attention_valid"
PILOT_AGE_KEY = "pilot_attention_age"
PILOT_STATE_KEY = "pilot_recurrent_state"
PILOT_SALIENCY_KEY = "pilot_saliency"

GUARDIAN_ACTION_KEY = "guardian_action"
INTERVENTION_KEY = "intervention"
DISTANCE_KEY = "attention_distance"
FALLBACK_KEY = "pilot_fallback"
GUARDIAN_FALLBACK_KEY = "guardian_fallback"
REASON_KEY = "switch_reason"
QP_STATUS_KEY = "qp_status"
QP_STATE_KEY = "qp_state"
SWITCH_CARRY_PREFIX = "switch_"
GATE_CARRY_PREFIX = "gate_"
