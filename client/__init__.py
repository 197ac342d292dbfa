"""telesdm.client: the operator side -- input devices, the teleop loop, the viewer, recordings.

Modules (import what you need; nothing heavy is imported here):

- :mod:`telesdm.client.devices`: the :class:`StylusDevice` plugins and their registry
  (``make_device("browser" | "scripted" | "replay" | "haptic" | "fake-haptic")``).
- :mod:`telesdm.client.devices.operators`: scripted operators with skilled / unskilled profiles.
- :mod:`telesdm.client.teleop`: :class:`TeleopLoop`, stylus -> mapping -> GD IK -> server.
- :mod:`telesdm.client.viewer`: the viser :class:`Viewer` with its operator panel.
- :mod:`telesdm.protocol.dataset`: the recorded data set (:class:`Trajectory`, loader).
- :mod:`telesdm.protocol.stylus_file`: the stylus ``.npz`` format.
- ``telesdm client`` / ``operator`` / ``record``: :mod:`.app`, :mod:`.operator`, :mod:`.record`.

See ``docs/client.md``.
"""
