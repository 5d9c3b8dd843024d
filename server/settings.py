"""Settings of the lab, read once at the edge from ``JENGA_`` environment variables.

The command line and the server read the same settings; the library (``jenga_core``) never
reads the environment, it is handed what it needs.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """``JENGA_DATA_DIR``: where runs write (default ``data/``); ``JENGA_DATABASE_URL``: the
    trial database (default: SQLite file ``jenga.db`` in the data folder; any SQLAlchemy URL,
    e.g. ``postgresql+psycopg://...``); ``JENGA_MUJOCO_GL``: MuJoCo's offscreen rendering
    back end (``egl`` or ``osmesa``)."""

    model_config = SettingsConfigDict(env_prefix="JENGA_", extra="ignore")

    data_dir: Path = Field(default=Path("data"))
    mujoco_gl: str = Field(default="egl", pattern="^(egl|osmesa|glfw)$")
    database_url: str | None = None
    host: str = "127.0.0.1"
    """``JENGA_HOST``: the address ``jenga serve`` binds (loopback by default)."""
    port: int = Field(default=8000, ge=1, le=65535)
    """``JENGA_PORT``: its port."""
    token: SecretStr | None = None
    """``JENGA_TOKEN``: the lab's access token (16 characters or more). Required to bind any
    address but loopback; when set, every request must carry it (``server/access.py``)."""
    viewers: bool = True
    """``JENGA_VIEWERS``: start the live viewers (viser, rerun) with the server."""
    viser_port: int = Field(default=8080, ge=0, le=65535)
    """``JENGA_VISER_PORT``: the viser 3D view of live sessions (0: any free port)."""
    rerun_web_port: int = Field(default=9090, ge=0, le=65535)
    """``JENGA_RERUN_WEB_PORT``: rerun's web viewer (0: any free port)."""
    rerun_grpc_port: int = Field(default=9876, ge=0, le=65535)
    """``JENGA_RERUN_GRPC_PORT``: the rerun gRPC server the viewer reads live recordings from."""
    job_workers: int = Field(default=1, ge=1, le=64)
    """``JENGA_JOB_WORKERS``: threads for jobs that need no session (training)."""
    keep_jobs: int = Field(default=100, ge=1, le=100_000)
    """``JENGA_KEEP_JOBS``: ended jobs the server holds in memory with the tail of their event
    streams (about a megabyte each); older ones are let go (their runs stay in the database)."""
    stream_interval: float = Field(default=0.05, ge=0.0, le=1.0)
    """``JENGA_STREAM_INTERVAL``: a job's events go to its streams at most this often, in seconds,
    those emitted meanwhile in one write (0: each batch at once). At the default, 20 writes a
    second a stream, a hundred browsers on one session cost its physics less."""
    max_job_workers: int = Field(default=max(1, os.cpu_count() or 1), ge=1, le=1024)
    """``JENGA_MAX_JOB_WORKERS``: worker processes one evaluation may ask for at most (default:
    this machine's cores; more only with a Ray cluster's)."""
    max_sessions: int = Field(default=8, ge=1, le=256)
    """``JENGA_MAX_SESSIONS``: open sessions at most."""
    frame_rate: float = Field(default=30.0, gt=0, le=240)
    """``JENGA_FRAME_RATE``: tower frames a second sent to the viewers while a session moves."""
    ray_address: str | None = None
    """``JENGA_RAY_ADDRESS``: run evaluations' cells on this Ray cluster (``ray.init(address=...)``);
    unset: a process pool on this machine."""
    frontend_dir: Path = Field(default=Path(__file__).resolve().parent.parent / "frontend_static")
    """``JENGA_FRONTEND_DIR``: the dashboard's files, served at ``/``."""
    shipped_model: Path = Field(default=Path(__file__).resolve().parent.parent / "data" / "models" / "hma-default")
    """``JENGA_SHIPPED_MODEL``: the small trained HMA model the lab ships (``--model shipped``)."""
    shipped_curve: Path = Field(default=Path(__file__).resolve().parent.parent / "data" / "evaluations" / "full")
    """``JENGA_SHIPPED_CURVE``: the learning curve's cell folder the lab ships; a lab imports its
    curve as an evaluation run on start (once a fingerprint and cell count)."""
    perception_weights: Path = Field(
        default=Path(__file__).resolve().parent.parent / "data" / "perception" / "segnet.npz"
    )
    """``JENGA_PERCEPTION_WEIGHTS``: the learned segmenter's weights (SegNet ``.npz``) robot sessions
    see with; when the file is missing they segment with the classical OpenCV baseline."""
    robot_observation: Literal["driver", "perception", "noise"] = "driver"
    """``JENGA_ROBOT_OBSERVATION``: how a robot session's games play: ``driver`` (through the robot
    driver ``JENGA_ROBOT_DRIVER``: motions sent, the camera segmented and tracked, the filtered
    force, the robot's own pose), ``perception`` (the same senses estimated on the simulation
    stepped directly, the probe placed by the push primitive) or ``noise`` (the true states plus
    the sensing layer's Gaussian noise)."""
    robot_driver: str = "emulated"
    """``JENGA_ROBOT_DRIVER``: the robot driver robot sessions play through, by its ``jenga.robots``
    entry-point name (``emulated``: the lab's MuJoCo rig; a lab's own hardware registers its own)."""
    robot_calibration_dir: Path = Field(default=Path(__file__).resolve().parent.parent / "data" / "calibration")
    """``JENGA_ROBOT_CALIBRATION_DIR``: where ``jenga calibrate`` writes each driver's measured
    observation noise (``<driver>.json``) and robot sessions' games read it from; a driver without
    a file there plays with the perception path's measured noise."""
    camera_every: int = Field(default=5, ge=1, le=1000)
    """``JENGA_CAMERA_EVERY``: a robot session's camera image (with its segmentation) goes to the
    run's rerun recording every this many samples of a push."""

    @property
    def database(self) -> str:
        """The database URL in force."""
        return self.database_url or f"sqlite:///{(self.data_dir / 'jenga.db').as_posix()}"

    @property
    def runs_dir(self) -> Path:
        return self.data_dir / "runs"

    @property
    def recordings_dir(self) -> Path:
        """Where each run's rerun recording (``run-<id>.rrd``) is saved."""
        return self.data_dir / "recordings"

    @property
    def models_dir(self) -> Path:
        return self.data_dir / "models"

    @property
    def renders_dir(self) -> Path:
        return self.data_dir / "renders"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings, read from the environment on first use."""
    return Settings()
