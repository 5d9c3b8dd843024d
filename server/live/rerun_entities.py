"""The names a run's rerun recording uses: its ids, its timelines and its entity paths.

A run's recording has the application id :data:`APPLICATION_ID` and the recording id
``jenga-run-<run_id>`` (:func:`recording_id`). Its entities lie on two timelines,
:data:`SAMPLE_TIMELINE` (``SampleEvent.global_sample``, the sample's index in the run) and
:data:`PUSH_TIMELINE` (``SampleEvent.push``, the push's ordinal in the run):

- ``force/fx``, ``force/fy``: the measured force in the push frame, newtons;
- ``block/displacement_mm``: the pushed block's displacement along the push, millimetres;
- ``tower/perturbation_mm``: the tower perturbation p, millimetres;
- ``belief/<concept>``: the belief in each concept after the sample (a probability, 0..1);
- ``belief/bars``: the belief vector as a bar chart, one bar per concept in the order of
  ``SampleEvent.concepts`` (rerun's bar chart has no labels; the dashboard labels its own bars);
- ``camera/overlay`` (robot sessions' games only, every few samples: ``CameraEvent``): the rig
  camera's patch around the pushed block with the segmentation drawn over it, as a JPEG
  (:mod:`server.live.rerun_overlay`).

Millimetres are for people reading the plots; what the sessions hand in is SI (metres,
newtons), scaled by :data:`MM_PER_M` when written.
"""

from __future__ import annotations

import rerun as rr

APPLICATION_ID = "jenga-lab"
"""The rerun application id of every recording of the lab (they share one blueprint)."""

SERVER_RECORDING_ID = "jenga-lab-live"
"""The recording that holds the gRPC server open (it carries no data)."""

SAMPLE_TIMELINE = "sample"
"""The timeline of a sample's index in its run (``SampleEvent.global_sample``)."""
PUSH_TIMELINE = "push"
"""The timeline of a push's ordinal in its run (``SampleEvent.push``)."""

FORCE_X = "force/fx"
"""The measured force along the push, push frame, newtons."""
FORCE_Y = "force/fy"
"""The measured force across the push, push frame, newtons."""
DISPLACEMENT = "block/displacement_mm"
"""The pushed block's displacement along the push, millimetres."""
PERTURBATION = "tower/perturbation_mm"
"""The tower perturbation p, millimetres."""
BELIEF = "belief"
"""The parent of the per-concept belief series (:func:`belief_entity`)."""
BELIEF_BARS = "belief/bars"
"""The belief vector as a bar chart, one bar per concept in ``SampleEvent.concepts`` order."""
CAMERA = "camera/overlay"
"""The robot camera's patch with its segmentation overlay, a JPEG."""

MM_PER_M = 1000.0
"""Millimetres per metre: displacement and perturbation are plotted in millimetres."""


def recording_id(run_id: int) -> str:
    """The explicit rerun recording id of run ``run_id``."""
    return f"jenga-run-{run_id}"


def belief_entity(concept: str) -> str:
    """The entity path of one concept's belief series (the name escaped as one path part)."""
    return str(rr.new_entity_path([BELIEF, concept]))
