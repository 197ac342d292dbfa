"""Completing an accepted task: the remembered remainder (:mod:`.plan`), a path under the arm's
speed and acceleration limits (:mod:`.path`) and the runner that streams it (:mod:`.completion`)."""
