"""telesdm.client: the operator side -- input devices, the teleop loop, take-over, the viewer.

- :mod:`.devices`: the :class:`StylusDevice` plugins, their registry, the scripted operators.
- :mod:`.teleop`: :class:`TeleopLoop`, stylus -> mapping -> GD IK -> server; its parts are
  :mod:`.takeover` (the lease policy), :mod:`.ik_fallback`, :mod:`.feedback`, :mod:`.stats`,
  :mod:`.reconnect`, :mod:`.rate_loop` and :mod:`.teleop_config`.
- :mod:`.viewer`: the viser :class:`Viewer` and its parts :mod:`.viewer_scene`,
  :mod:`.viewer_panel` and :mod:`.teach`; :mod:`.homing` brings the arm home; :mod:`.assisted`
  drives until the intention service offers, and accepts. See ``docs/client.md``.
"""
