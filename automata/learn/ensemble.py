"""K learned IKD members as one ONNX graph that also says how sure it is.

``automata train --ensemble K`` trains K ``LearnedIKD`` members on the same split with seeds
seed, seed + 1, ... (different initialisation and batch order: the members agree where the
data pinned the function down and spread where it did not) and exports them as one graph with
three outputs (``model_contract.ENSEMBLE_OUTPUTS``): the members' mean command, its per-output
std across members, and the IMU window's out-of-range score.

The members' weights are stacked so the graph has about as many ops as one model: the first
layers of all members are one MatMul 600 -> K*256 (with each member's IMU standardisation
folded in, as ``FoldedLearnedIKD`` does), every later layer one batched MatMul over [K, ...].
K separate subgraphs would cost K times the per-op overhead, which dominates a network this
small.

The IMU score: per-channel mean and std of the window (12 summary features), each as its
distance from the middle of the training split's range in half-ranges, the largest of them:
at most 1 on every training window (``ImuFeatureRange.score_ref``), 2 for a feature as far
beyond the training range as the range is wide. Min/max rather than a z-score about a median:
the training data mix terrains, so a feature's distribution has several modes and a median's
z-score flags the rarer terrain's own windows.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt
import onnxruntime as ort
import torch
from torch import Tensor, nn

from automata import model_contract as mi
from automata.control.ikd import session_options
from automata.learn.dataset import Dataset
from automata.learn.errors import ParityError
from automata.learn.export import (
    PARITY_TOLERANCE,
    ExportReport,
    _finish,
    _to_onnx,
    checked_target,
    model_metadata,
    write_verified,
)
from automata.learn.nets import LearnedIKD
from automata.learn.train import TrainConfig, TrainResult, train

# A half-range below this (SI units) is a feature the training data held constant (a
# simulator's noiseless axis): judge it on this scale instead of dividing by ~0.
MIN_FEATURE_SCALE: Final = 1e-3
# command_std is measured in units of its validation 95th percentile: 5 % of validation
# samples are above 1, by construction.
STD_REF_QUANTILE: Final = 95.0
# The imu_score is compared with the parity tolerance's companion: the score is a max of
# ratios, float32 rounding in the graph moves it by far less than this.
SCORE_PARITY_TOLERANCE: Final = 1e-3
MAX_MEMBERS: Final = 16


def window_features(
    imu: npt.NDArray[np.float32], offset: npt.NDArray[np.float32]
) -> npt.NDArray[np.float64]:
    """The summary features of windows [N, W, 6] about ``offset`` (the training split's
    per-channel mean): the mean, then the mean square, of (x - offset) per channel [N, 12].
    The mean square is the vibration level and the bias together; the graph computes the
    same with one matrix product."""
    x = imu.astype(np.float64) - offset.astype(np.float64)
    return np.concatenate([x.mean(axis=1), (x * x).mean(axis=1)], axis=1)


@dataclass(frozen=True)
class ImuFeatureRange:
    """Where the training split's window features lie: the middle and half-width of each
    feature's range, and the largest score any training window got (1 up to rounding)."""

    offset: npt.NDArray[np.float32]  # [6] the training split's per-channel IMU mean
    center: npt.NDArray[np.float32]  # [12]
    scale: npt.NDArray[np.float32]
    score_ref: float

    @staticmethod
    def fit(imu: npt.NDArray[np.float32], offset: npt.NDArray[np.float32]) -> ImuFeatureRange:
        f = window_features(imu, offset)
        lo, hi = f.min(axis=0), f.max(axis=0)
        center = (lo + hi) / 2
        scale = np.maximum((hi - lo) / 2, MIN_FEATURE_SCALE)
        ref = float(np.max(np.abs(f - center) / scale))
        return ImuFeatureRange(
            offset.astype(np.float32), center.astype(np.float32), scale.astype(np.float32), ref
        )

    def score(self, imu: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
        """The largest feature distance in half-ranges per window [N] (the graph's imu_score)."""
        z = np.abs(window_features(imu, self.offset) - self.center) / self.scale
        out: npt.NDArray[np.float64] = z.max(axis=1)
        return out


def _block_diagonal(blocks: list[Tensor]) -> Tensor:
    out: Tensor = torch.block_diag(*blocks)  # type: ignore[no-untyped-call]
    return out


class StackedEnsemble(nn.Module):
    """K ``LearnedIKD`` members as 2-D matrix products: (imu, desired) -> (command mean,
    command std, imu_score). Members must share the normalisation (trained on one split).

    Every layer of the K members is one MatMul + Add (+ Relu), which onnxruntime fuses into
    one Gemm: the first layer [600, H] once when the members share it (``train_ensemble``
    trains them so) or concatenated [600, K*H]; the second once too when shared ("trunk"),
    else concatenated [H, K*H] (block diagonal [K*H, K*H] without a shared first layer); the
    small later layers concatenated after a shared input, else block diagonal,
    whose zero blocks cost less than the ops a batched form adds. The desired standardisation
    and the output scaling are folded into the head's first and last layers.
    """

    def __init__(self, members: list[LearnedIKD], features: ImuFeatureRange) -> None:
        super().__init__()
        if not 1 <= len(members) <= MAX_MEMBERS:
            raise ValueError(f"an ensemble has 1..{MAX_MEMBERS} members, got {len(members)}")
        ref = members[0]
        for m in members[1:]:
            for name in (
                "imu_mean",
                "imu_std",
                "desired_mean",
                "desired_std",
                "correction_mean",
                "correction_std",
            ):
                if not torch.equal(getattr(m, name), getattr(ref, name)):
                    raise ValueError(f"ensemble members differ in {name}: train them on one split")
        self.k = len(members)
        self.imu_window = ref.imu_window
        self.kind: mi.ModelKind = "learned"

        def lin(m: LearnedIKD, seq: str, i: int) -> tuple[Tensor, Tensor]:
            layer = getattr(m, seq)[i]
            assert isinstance(layer, nn.Linear)
            return layer.weight.double().T, layer.bias.double()  # [in, out], [out]

        def shared(i: int) -> bool:
            w0, b0 = lin(ref, "encoder", i)
            return all(
                torch.equal(w, w0) and torch.equal(b, b0)
                for w, b in (lin(m, "encoder", i) for m in members[1:])
            )

        self.shared_first = shared(0)
        self.shared_trunk = self.shared_first and shared(2)  # the first two layers

        def param(t: Tensor) -> nn.Parameter:
            return nn.Parameter(t.float().contiguous(), requires_grad=False)

        with torch.no_grad():
            mean = ref.imu_mean.double().repeat(ref.imu_window)  # [600], channel fastest
            std = ref.imu_std.double().repeat(ref.imu_window)
            firsts = members[:1] if self.shared_first else members
            w1, b1 = [], []
            for m in firsts:  # the IMU standardisation folded in, as FoldedLearnedIKD does
                w, b = lin(m, "encoder", 0)
                w1.append(w / std[:, None])
                b1.append(b - ((mean / std)[:, None] * w).sum(dim=0))
            self.w1, self.b1 = param(torch.cat(w1, dim=1)), param(torch.cat(b1))
            l2 = [lin(m, "encoder", 2) for m in members[: 1 if self.shared_trunk else None]]
            w2 = [w for w, _ in l2]
            self.w2 = param(torch.cat(w2, dim=1) if self.shared_first else _block_diagonal(w2))
            self.b2 = param(torch.cat([b for _, b in l2]))
            l3 = [lin(m, "encoder", 4) for m in members]
            w3 = [w for w, _ in l3]
            self.w3 = param(torch.cat(w3, dim=1) if self.shared_trunk else _block_diagonal(w3))
            self.b3 = param(torch.cat([b for _, b in l3]))
            # Head layer 1 on [embeddings (K*2), raw desired (2)]: (d - dm) / ds folded in.
            h1 = [lin(m, "head", 0) for m in members]
            dm, ds = ref.desired_mean.double(), ref.desired_std.double()
            emb = _block_diagonal([w[:2] for w, _ in h1])
            des = torch.cat([w[2:] / ds[:, None] for w, _ in h1], dim=1)
            self.h1 = param(torch.cat([emb, des], dim=0))
            self.hb1 = param(
                torch.cat([b - ((dm / ds)[:, None] * w[2:]).sum(dim=0) for w, b in h1])
            )
            h2 = [lin(m, "head", 2) for m in members]
            self.h2 = param(_block_diagonal([w for w, _ in h2]))
            self.hb2 = param(torch.cat([b for _, b in h2]))
            # Last layer: each member's correction in SI units (out * std + mean folded in) as
            # its deviation from the members' mean, then the mean itself: [B, K*2 + 2], all
            # linear in the last hidden layer, so the mean costs no op of its own.
            cs, cm = ref.correction_std.double(), ref.correction_mean.double()
            h3 = [lin(m, "head", 4) for m in members]
            w = _block_diagonal([w * cs[None, :] for w, _ in h3])  # [K*32, K*2]
            bias = torch.cat([b * cs + cm for _, b in h3])  # [K*2]
            to_mean = torch.eye(2, dtype=torch.float64).repeat(self.k, 1) / self.k  # [K*2, 2]
            centring = torch.eye(2 * self.k, dtype=torch.float64) - to_mean.repeat(1, self.k)
            self.h3 = param(torch.cat([w @ centring, w @ to_mean], dim=1))
            self.hb3 = param(torch.cat([bias @ centring, bias @ to_mean]))
            self.to_mean = param(to_mean)  # deviations^2 [B, K*2] -> variance [B, 2]
            # IMU features: the window's per-channel mean and mean square about the training
            # mean (no cancellation in float32) by one matrix product, already as distances
            # from the training range's middle in half-ranges.
            n = ref.imu_window * 6
            inv = 1.0 / torch.from_numpy(features.scale.astype(np.float64))
            avg = torch.zeros(2 * n, 12, dtype=torch.float64)
            for c in range(6):
                avg[c:n:6, c] = 1.0 / ref.imu_window
                avg[n + c :: 6, 6 + c] = 1.0 / ref.imu_window
            self.avg = param(avg * inv[None, :])
            self.avg_bias = param(-torch.from_numpy(features.center.astype(np.float64)) * inv)
            offset = torch.from_numpy(features.offset).double().repeat(ref.imu_window)
            self.imu_offset = param(offset)
        self.features = features

    def forward(self, imu: Tensor, desired: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        b = imu.shape[0]
        x = imu.reshape(b, self.imu_window * 6)
        h = torch.relu(x @ self.w1 + self.b1)  # [B, H] shared, or [B, K*H]
        h = torch.relu(h @ self.w2 + self.b2)  # [B, K*H]
        e = h @ self.w3 + self.b3  # [B, K*2]: each member's embedding
        z = torch.relu(torch.cat([e, desired], dim=1) @ self.h1 + self.hb1)
        z = torch.relu(z @ self.h2 + self.hb2)
        out = z @ self.h3 + self.hb3  # [B, K*2 + 2]: deviations from the mean, the mean
        dev, correction = out[:, : 2 * self.k], out[:, 2 * self.k :]
        std = ((dev * dev) @ self.to_mean).sqrt()
        xc = x - self.imu_offset
        z_imu = torch.cat([xc, xc * xc], dim=1) @ self.avg + self.avg_bias  # [B, 12]
        score = z_imu.abs().amax(dim=1, keepdim=True)
        return desired + correction, std, score


def reference(
    members: list[LearnedIKD],
    features: ImuFeatureRange,
    imu: npt.NDArray[np.float32],
    desired: npt.NDArray[np.float32],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Mean, std and imu_score from the members as trained (unfolded, one by one): what the
    exported graph must reproduce."""
    with torch.no_grad():
        i, d = torch.from_numpy(imu), torch.from_numpy(desired)
        preds = np.stack([m(i, d).double().numpy() for m in members])
    return preds.mean(axis=0), preds.std(axis=0), features.score(imu)


ShareMode = Literal["none", "first", "trunk"]
# Layers (state-dict prefixes) the members take from member 0, frozen, per share mode.
_SHARED: Final[dict[str, tuple[str, ...]]] = {
    "none": (),
    "first": ("encoder.0.",),
    "trunk": ("encoder.0.", "encoder.2."),
}


def train_ensemble(
    ds: Dataset,
    k: int,
    config: TrainConfig | None = None,
    *,
    progress: bool = False,
    share: ShareMode = "trunk",
) -> list[TrainResult]:
    """K learned members, member i seeded config.seed + i; member 0 is the plain model of
    ``config``, and the others train on its ``share``d layers, frozen.

    The first layer (600 -> 256) is 70 % of a member's arithmetic and the second (256 -> 256)
    30 %. "first": the graph runs the first once and K members cost about 1 + 0.3 (K - 1)
    single models; they differ in everything after it (66 k weights each). "trunk": both are
    shared and K members cost about one model; they differ only in the embedding's last
    layer and the head (1.8 k weights each), so their spread is smaller and blinder to the
    IMU. "none": K independent members, K times the arithmetic."""
    cfg = config or TrainConfig()
    if not 1 <= k <= MAX_MEMBERS:
        raise ValueError(f"--ensemble: 1..{MAX_MEMBERS} members, got {k}")
    first = train("learned", ds, cfg, progress=progress)
    prefixes = _SHARED[share]
    shared = {
        name: value.detach().clone()
        for name, value in first.model.state_dict().items()
        if name.startswith(prefixes)
    }
    rest = [
        train(
            "learned",
            ds,
            dataclasses.replace(cfg, seed=cfg.seed + i),
            progress=progress,
            frozen=shared or None,
        )
        for i in range(1, k)
    ]
    return [first, *rest]


@dataclass(frozen=True, slots=True)
class Calibration:
    """What the policy's uncertainty is measured in, and how predicted std meets real error."""

    std_ref: tuple[float, float]  # (speed, curvature): validation p95 of command_std
    imu_score_ref: float
    table: dict[str, Any]  # for the card


def _bins(std: npt.NDArray[np.float64], err: npt.NDArray[np.float64], n: int) -> list[Any]:
    edges = np.quantile(std, np.linspace(0.0, 1.0, n + 1))
    rows = []
    for j in range(n):
        lo, hi = edges[j], edges[j + 1]
        sel = (std >= lo) & ((std <= hi) if j == n - 1 else (std < hi))
        if not sel.any():
            continue
        rows.append(
            {
                "std_lo": float(lo),
                "std_hi": float(hi),
                "mean_std": float(std[sel].mean()),
                "rmse": float(np.sqrt(np.mean(err[sel] ** 2))),
                "samples": int(sel.sum()),
            }
        )
    return rows


def calibrate(
    members: list[LearnedIKD],
    features: ImuFeatureRange,
    imu: npt.NDArray[np.float32],
    desired: npt.NDArray[np.float32],
    command: npt.NDArray[np.float32],
    *,
    low: float,
    high: float,
    bins: int = 5,
) -> Calibration:
    """On the validation split: the std reference, bins of predicted std against the RMSE of
    the mean, and the share of samples over the policy's thresholds (``low``, ``high``)."""
    mean, std, score = reference(members, features, imu, desired)
    ref = np.percentile(std, STD_REF_QUANTILE, axis=0)
    std_ref = (float(ref[0]), float(ref[1]))
    err = mean - command.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        u_std = np.where(ref > 0, std / np.where(ref > 0, ref, 1.0), 0.0).max(axis=1)
    u_imu = score / features.score_ref if features.score_ref > 0 else np.zeros_like(score)
    u = np.maximum(u_std, u_imu)
    table = {
        "members": len(members),
        "std_ref_quantile": STD_REF_QUANTILE,
        "std_ref": {"speed": std_ref[0], "curvature": std_ref[1]},
        "imu_score_ref": features.score_ref,
        "bins": {
            "speed": _bins(std[:, 0], err[:, 0], bins),
            "curvature": _bins(std[:, 1], err[:, 1], bins),
        },
        "thresholds": {"low": low, "high": high},
        "over": {
            name: {
                "low": float(np.mean(x > low)),
                "high": float(np.mean(x > high)),
            }
            for name, x in (("u", u), ("u_std", u_std), ("u_imu", u_imu))
        },
        "samples": len(desired),
    }
    return Calibration(std_ref, features.score_ref, table)


def _run_all(session: ort.InferenceSession, imu: Any, desired: Any) -> list[Any]:
    out: list[Any] = session.run(
        list(mi.ENSEMBLE_OUTPUTS), {mi.INPUT_IMU: imu, mi.INPUT_DESIRED: desired}
    )
    return out


def _parity(
    got: list[Any], want: tuple[Any, Any, Any], path: Path, what: str
) -> tuple[float, float]:
    cmd = float(max(np.max(np.abs(got[0] - want[0])), np.max(np.abs(got[1] - want[1]))))
    score = float(np.max(np.abs(got[2][:, 0] - want[2])))
    if not (cmd <= PARITY_TOLERANCE and score <= SCORE_PARITY_TOLERANCE):
        raise ParityError(
            f"{path}: onnxruntime differs from the members in torch ({what}) by {cmd:.3g} "
            f"(command, std; tolerance {PARITY_TOLERANCE}) and {score:.3g} (imu_score; "
            f"tolerance {SCORE_PARITY_TOLERANCE}); no model written"
        )
    return cmd, score


def export_ensemble(
    members: list[LearnedIKD],
    features: ImuFeatureRange,
    calibration: Calibration,
    path: str | Path,
    *,
    data_hash: str,
    imu: npt.NDArray[np.float32],
    desired: npt.NDArray[np.float32],
    dynamic_batch: bool = True,
    created: str | None = None,
    latency: dict[str, Any] | None = None,
    coverage: dict[str, Any] | None = None,
) -> ExportReport:
    """Export the members as one graph, check it against the members one by one in torch on
    (imu, desired) (batch-1 sample by sample, and the dynamic twin in one batch), then write."""
    path = checked_target(path, desired)
    for m in members:
        m.eval()
    graph = StackedEnsemble(members, features).eval()
    meta = model_metadata("learned", data_hash, created, graph.imu_window, latency, coverage)
    meta |= mi.expected_metadata("learned", graph.imu_window, ensemble=graph.k)
    meta[mi.META_STD_REF] = ",".join(repr(x) for x in calibration.std_ref)
    meta[mi.META_IMU_SCORE_REF] = repr(calibration.imu_score_ref)
    imu = np.ascontiguousarray(imu, dtype=np.float32)
    desired = np.ascontiguousarray(desired, dtype=np.float32)
    want = reference(members, features, imu, desired)
    data = _finish(
        _to_onnx(graph, "learned", graph.imu_window, False, mi.ENSEMBLE_OUTPUTS), meta, path
    )
    s = ort.InferenceSession(data, session_options(), providers=["CPUExecutionProvider"])
    rows = [_run_all(s, imu[i : i + 1], desired[i : i + 1]) for i in range(len(desired))]
    got = [np.concatenate([r[j] for r in rows]) for j in range(3)]
    parity, _ = _parity(got, want, path, "batch 1")
    dyn_data = dyn_parity = None
    if dynamic_batch:
        dyn_data = _finish(
            _to_onnx(graph, "learned", graph.imu_window, True, mi.ENSEMBLE_OUTPUTS, 2),
            meta,
            path,
        )
        sd = ort.InferenceSession(dyn_data, session_options(), providers=["CPUExecutionProvider"])
        dyn_parity, _ = _parity(_run_all(sd, imu, desired), want, path, "dynamic batch")
    return write_verified(path, data, dyn_data, meta, len(desired), parity, dyn_parity)
