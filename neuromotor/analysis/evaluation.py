"""Evaluating a trained preparation network on arbitrary targets (Sec. IV-A-3, Fig. 6).

``evaluate(checkpoint_dir, targets_file, out_json)`` rebuilds the run of a training checkpoint
(same seed, so the same execution network), loads the learned weights, reads the targets
(``CenterOutTask.read_targets_csv``: ``x_m,y_m`` in the task frame or ``angle_deg,radius_m``
around the start), runs noise-free reaches and writes the final errors.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from ..training import load_trained, noise_free_evaluation, reach_evaluation

__all__ = ["evaluate"]


def evaluate(
    checkpoint_dir: str | Path,
    targets_file: str | Path,
    out_json: str | Path,
    figure: str | Path | None = None,
    device: str | torch.device | None = None,
) -> dict:
    """Noise-free reaches of the targets in ``targets_file`` by a trained network.

    Args:
        checkpoint_dir: a training run directory (holds ``checkpoint.pt``).
        targets_file: CSV of targets (``x_m,y_m`` or ``angle_deg,radius_m``).
        out_json: where the results are written (JSON).
        figure: optional PNG of the reaches (Fig. 6).
        device: where the reaches run (None: CPU).

    Returns:
        dict with ``targets_m``, ``final_error_mm`` per target, ``mean_error_mm``,
        ``std_error_mm``, ``final_speed_mps``, ``loss`` (the task's: eq. 32, plus the trajectory
        costs if the run has them, then also ``trajectory_loss``), the reach measures
        (``training.reach_evaluation``: per target ``linearity``, ``speed_profile_r2``,
        ``speed_peaks``, ``peak_speed_mps``, ``movement_time_s``; ``mean_linearity``,
        ``mean_speed_profile_r2``, ``reach_summary``), ``episodes`` trained and ``seed``.
    """
    config, setup, ckpt = load_trained(checkpoint_dir, device)
    targets = setup.task.read_targets_csv(targets_file, dtype=setup.net.J_p.dtype)
    ev = noise_free_evaluation(setup, targets)
    result = {
        "checkpoint": str(Path(checkpoint_dir)),
        "targets_file": str(Path(targets_file)),
        "seed": config.seed,
        "method": config.method,
        "network": config.network,
        "episodes": ckpt["loop"]["episodes"],
        "targets_m": targets.tolist(),
        "final_error_mm": ev["final_error_mm"],
        "mean_error_mm": ev["mean_error_mm"],
        "std_error_mm": ev["std_error_mm"],
        "final_speed_mps": ev["final_speed_mps"],
        "loss": ev["loss"],
        **{k: ev[k] for k in ("trajectory_loss", "mean_trajectory_loss") if k in ev},
        **reach_evaluation(setup, targets),
    }
    out_json = Path(out_json)
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(result, indent=1))
    if figure is not None:
        from ..plotting.learning import plot_reaches, recorded_reaches

        _, reach = recorded_reaches(setup, targets)
        plot_reaches(
            reach.trajectory.hand_position_m.cpu().numpy(),
            targets.cpu().numpy(),
            setup.task.start_hand(dtype=torch.float64).cpu().numpy(),
            [str(i + 1) for i in range(len(targets))],
            figure,
            title=f"{len(targets)} targets, mean error {ev['mean_error_mm']:.2f} mm",
        )
    return result
