r"""LeakNet's inference as one compiled pass per batch: the same network, without torch, for small batches.

A decision of a single env scores a few windows (one per control step). Through torch a call
on them costs about two milliseconds, nearly all of it dispatch (some 80 operations, each
through the interpreter and ATen) and the padding of the batch to 16 rows that makes torch's
kernels batch-invariant (:mod:`.invariance`); the network's arithmetic is about 175 k
multiply-adds a window. :class:`CompiledLeakNet` takes a LeakNet's weights once (eval mode:
each ``BatchNorm`` folded into its convolution, the anchor templates kept apart) and runs the
forward pass, the decoding and the scores (``run_model``'s outputs, ``OUTPUT_KEYS``) in one
numba function over the rows.

Rounding
--------
Every operation is computed in float64 from the float32 inputs and weights that the eager
model reads, so the outputs differ from the eager model's (float32 throughout) by the eager
model's own rounding: about 1e-6 on logits and angles (``tests/test_compiled_forward.py``
checks the bound). The speed-interpolated template is mixed before its correlation, not
after (the same value by linearity: two anchors' weights are non-zero, so it is 8x cheaper).

Batch invariance
----------------
Each window is computed by the same code, alone, whatever else is in the batch: its outputs
have the same bits in any batch (of any size, at any place), with no padding. Batches from
``PARALLEL_MIN_ROWS`` rows are split over numba's threads by rows, which keeps each row's
code and bits.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch

from .mf_inputs import COL_COS, COL_LOG_STAT_WIDE, COL_SIN
from .model import OUTPUT_KEYS, LeakNet

# From this many windows a batch is spread over numba's threads (each row's bits unchanged).
PARALLEL_MIN_ROWS = 64
_TWO_PI = 2.0 * math.pi

# Columns of the integer layout table of the convolution blocks.
_B_C_IN, _B_C_OUT, _B_KERNEL, _B_STRIDE, _B_L_IN, _B_L_OUT, _B_W_OFFSET, _B_B_OFFSET = range(8)
# Entries of the flag vector.
_F_MF, _F_ENVELOPE, _F_TEMPERATURE, _F_CENTRING, _F_SELECTION_ONLY = range(5)
# Entries of the scalar vector.
_S_LOG_SCALE, _S_SPEED_MAX, _S_ANCHOR0, _S_ANCHOR_STEP = range(4)


def _floats(array) -> np.ndarray:
    array = np.asarray(array)
    return array if array.dtype in (np.float32, np.float64) else array.astype(np.float64)


def _f64(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().to("cpu", torch.float64).numpy().copy()


class CompiledLeakNet:
    """The inference of one LeakNet (in eval mode) with its weights prepared for the compiled pass.

    Parameters
    ----------
    model : LeakNet
        Read once; later changes to its weights are not seen (build another).

    Notes
    -----
    Call it as ``net(forces, speed, pressure, mf=None)`` with ``forces`` (N, W, 2), ``speed``
    (N, W), ``pressure`` (N,) and, for a model with ``ModelParams.mf_inputs``, ``mf``
    (N, N_MF); it returns ``run_model``'s dict of (N,) float64 arrays (``OUTPUT_KEYS``).
    """

    def __init__(self, model: LeakNet) -> None:
        if model.training:
            raise ValueError("CompiledLeakNet needs a model in eval mode (its BatchNorm statistics)")
        p = model.params
        self.window_samples = w = int(model.window_samples)
        self.mf_inputs = bool(p.mf_inputs)
        self.n_mf = int(model.mf_mean.numel()) if p.mf_inputs else 0
        with torch.no_grad():
            # Convolution blocks with their BatchNorm folded in: weight (K, C_in, C_out), bias (C_out).
            weights, biases, layout = [], [], []
            length, w_offset, b_offset = w, 0, 0
            for block in model.blocks:
                conv, norm = block.conv, block.norm
                c_out, c_in, k = conv.weight.shape
                stride = conv.stride[0]
                out_length = (length + 2 * (k // 2) - k) // stride + 1
                scale = _f64(norm.weight) / np.sqrt(_f64(norm.running_var) + float(norm.eps))
                weight = _f64(conv.weight) * scale[:, None, None]
                weights.append(np.ascontiguousarray(weight.transpose(2, 1, 0)).ravel())
                biases.append(_f64(norm.bias) - _f64(norm.running_mean) * scale)
                layout.append((c_in, c_out, k, stride, length, out_length, w_offset, b_offset))
                w_offset += weight.size
                b_offset += c_out
                length = out_length
            self._conv_w = np.concatenate(weights)
            self._conv_b = np.concatenate(biases)
            self._layout = np.array(layout, dtype=np.int64)
            c_last = int(self._layout[-1, _B_C_OUT])
            # First MLP layer: torch flattens (C, L) channel-major; the pass keeps (L, C).
            w1 = _f64(model.mlp[0].weight)  # (hidden, C*L + n_cond)
            flat = c_last * length
            conv_part = w1[:, :flat].reshape(-1, c_last, length).transpose(0, 2, 1).reshape(-1, flat)
            self._w1 = np.ascontiguousarray(np.concatenate([conv_part, w1[:, flat:]], axis=1).T)
            self._b1 = _f64(model.mlp[0].bias)
            self._w2 = np.ascontiguousarray(_f64(model.mlp[2].weight).T)
            self._b2 = _f64(model.mlp[2].bias)
            self._wh = np.ascontiguousarray(_f64(model.heads.weight).T)
            self._bh = _f64(model.heads.bias)
            self._ws = np.ascontiguousarray(_f64(model.size_head.weight).T)
            self._bs = _f64(model.size_head.bias)
            # Linear angle path: decimation (K, 2, C), anchor templates (J, 2, C, taps).
            self._dec_w = np.ascontiguousarray(_f64(model.decimate.weight).transpose(2, 1, 0))
            self._dec_stride = int(model.decimate.stride[0])
            self._dec_pad = int(model.decimate.padding[0])
            self._templates = np.ascontiguousarray(_f64(model.templates))
            anchors = _f64(model.anchors)
            self._positions = int(model.positions)
            # Normalisation: input scales, conditioning and mf statistics, size statistics.
            self._input_scale = np.concatenate([_f64(model.force_scale), _f64(model.speed_scale)])
            self._cond_mean, self._cond_std = _f64(model.cond_mean), _f64(model.cond_std)
            self._mf_mean = _f64(model.mf_mean) if p.mf_inputs else np.zeros(0)
            self._mf_std = _f64(model.mf_std) if p.mf_inputs else np.ones(0)
            self._size_mean, self._size_std = _f64(model.size_mean), _f64(model.size_std)
            self._scalars = np.array(
                [
                    float(model.angle_log_scale),
                    float(model.speed_max) if p.speed_envelope else math.inf,
                    anchors[0],
                    anchors[1] - anchors[0] if anchors.size > 1 else 1.0,
                ]
            )
        self._flags = np.array(
            [p.mf_inputs, p.speed_envelope, p.angle_temperature, p.centring, p.centring_use == "selection"],
            dtype=np.bool_,
        )
        self._index = np.array(
            [
                -1 if model.gate_index is None else model.gate_index,
                -1 if model.temperature_index is None else model.temperature_index,
                -1 if model.centre_index is None else model.centre_index,
            ],
            dtype=np.int64,
        )
        self._mf_columns = np.array([COL_LOG_STAT_WIDE, COL_COS, COL_SIN], dtype=np.int64)
        # Scratch for the widest activation: the (W, 3) input or a block's (L_out, C_out).
        widest = int(max(3 * w, (self._layout[:, _B_C_OUT] * self._layout[:, _B_L_OUT]).max()))
        self._net = (
            self._conv_w,
            self._conv_b,
            self._layout,
            self._w1,
            self._b1,
            self._w2,
            self._b2,
            self._wh,
            self._bh,
            self._ws,
            self._bs,
            self._dec_w,
            self._dec_stride,
            self._dec_pad,
            self._templates,
            self._positions,
            self._input_scale,
            self._cond_mean,
            self._cond_std,
            self._mf_mean,
            self._mf_std,
            self._size_mean,
            self._size_std,
            self._scalars,
            self._flags,
            self._index,
            self._mf_columns,
            widest,
        )

    def __call__(self, forces, speed, pressure, mf=None) -> dict[str, np.ndarray]:
        # float32 or float64 arrays as they are (the pass rounds each input to float32).
        forces, speed, pressure = _floats(forces), _floats(speed), _floats(pressure)
        n, w = forces.shape[0], self.window_samples
        if forces.shape != (n, w, 2) or speed.shape != (n, w) or pressure.shape != (n,):
            raise ValueError(
                f"forces must be (N, {w}, 2), speed (N, {w}) and pressure (N,), got "
                f"{forces.shape}, {speed.shape}, {pressure.shape}"
            )
        if self.mf_inputs:
            if mf is None or np.shape(mf) != (n, self.n_mf):
                raise ValueError(
                    f"this LeakNet reads the matched filter's inputs: mf must have shape ({n}, {self.n_mf}), "
                    f"got {None if mf is None else np.shape(mf)}"
                )
            mf = _floats(mf)
        else:
            mf = np.zeros((n, 0), dtype=np.float32)
        out = np.empty((len(OUTPUT_KEYS), n))
        kernel = _forward_parallel if n >= PARALLEL_MIN_ROWS else _forward_serial
        kernel(forces, speed, pressure, mf, self._net, out)
        return dict(zip(OUTPUT_KEYS, out))


@numba.njit(cache=True, inline="always")
def _f32(x):
    # An input as the eager model reads it: rounded to float32 (then float64: numba's float()
    # keeps a float32 and math's functions would compute in float32).
    return np.float64(np.float32(x))


@numba.njit(cache=True, inline="always")
def _softplus(x):
    # torch.nn.functional.softplus (beta 1, threshold 20)
    return x if x > 20.0 else math.log1p(math.exp(x))


@numba.njit(cache=True, inline="always")
def _log_sigmoid(x):
    return min(x, 0.0) - math.log1p(math.exp(-abs(x)))


@numba.njit(cache=True)
def _dense(x, n_in, weight, bias, out, relu):
    """``out = x[:n_in] @ weight + bias`` (``weight`` (n_in, n_out)), ReLU'd if ``relu``."""
    n_out = bias.shape[0]
    for o in range(n_out):
        out[o] = bias[o]
    for i in range(n_in):
        v = x[i]
        if v != 0.0:
            for o in range(n_out):
                out[o] += weight[i, o] * v
    if relu:
        for o in range(n_out):
            if out[o] < 0.0:
                out[o] = 0.0


@numba.njit(cache=True)
def _conv(h, c_in, l_in, weight, w_offset, bias, b_offset, c_out, kernel, stride, l_out, out):
    """Strided, zero-padded ``Conv1d`` with bias and ReLU on time-major ``h`` (l_in, c_in)
    into ``out`` (l_out, c_out); ``weight`` flat (kernel, c_in, c_out) from ``w_offset``."""
    pad = kernel // 2
    for t in range(l_out):
        base = t * c_out
        for o in range(c_out):
            out[base + o] = bias[b_offset + o]
        for k in range(kernel):
            s = t * stride + k - pad
            if s < 0 or s >= l_in:
                continue
            for c in range(c_in):
                v = h[s * c_in + c]
                row = w_offset + (k * c_in + c) * c_out
                for o in range(c_out):
                    out[base + o] += weight[row + o] * v
        for o in range(c_out):
            if out[base + o] < 0.0:
                out[base + o] = 0.0


@numba.njit(cache=True)
def _row(
    i,
    forces,
    speed,
    pressure,
    mf,
    conv_w,
    conv_b,
    layout,
    w1,
    b1,
    w2,
    b2,
    wh,
    bh,
    ws,
    bs,
    dec_w,
    dec_stride,
    dec_pad,
    templates,
    positions,
    input_scale,
    cond_mean,
    cond_std,
    mf_mean,
    mf_std,
    size_mean,
    size_std,
    scalars,
    flags,
    index,
    mf_columns,
    buf_a,
    buf_b,
    mixed,
    decimated,
    zc_in,
    hidden,
    zc,
    heads,
    size_in,
    size,
    out,
):
    """One window's outputs into ``out[:, i]`` (``OUTPUT_KEYS`` order); the rest is scratch."""
    w = forces.shape[1]
    # Input transform (LeakNet.raw_inputs) and scaling, time-major (W, 3).
    mean_v = 0.0
    mean_1 = 0.0
    mean_2 = 0.0
    for t in range(w):
        mean_v += _f32(speed[i, t])
        mean_1 += _f32(forces[i, t, 0])
        mean_2 += _f32(forces[i, t, 1])
    mean_v /= w
    mean_1 /= w
    mean_2 /= w
    sign = -1.0 if mean_v < 0.0 else 1.0
    s1, s2, s3 = sign / input_scale[0], sign / input_scale[1], sign / input_scale[2]
    for t in range(w):
        buf_a[3 * t] = (_f32(forces[i, t, 0]) - mean_1) * s1
        buf_a[3 * t + 1] = (_f32(forces[i, t, 1]) - mean_2) * s2
        buf_a[3 * t + 2] = (_f32(speed[i, t]) - mean_v) * s3
    abs_v = abs(mean_v)
    cond_0 = min(abs_v, scalars[_S_SPEED_MAX]) if flags[_F_ENVELOPE] else abs_v
    n_cond = cond_mean.shape[0]
    n_mf = mf_mean.shape[0]
    cond_1 = sign * (_f32(speed[i, w - 1]) - _f32(speed[i, 0]))
    cond_2 = _f32(pressure[i])

    # Linear template path: decimate the two force channels, mix the template at |v_bar|.
    c_lin = dec_w.shape[2]
    k_dec = dec_w.shape[0]
    for p in range(positions):
        for o in range(c_lin):
            decimated[p, o] = 0.0
        for k in range(k_dec):
            s = p * dec_stride + k - dec_pad
            if s < 0 or s >= w:
                continue
            for c in range(2):
                v = buf_a[3 * s + c]
                for o in range(c_lin):
                    decimated[p, o] += dec_w[k, c, o] * v
    j_count, _, _, taps = templates.shape
    for a in range(2):
        for c in range(c_lin):
            for tap in range(taps):
                mixed[a, c, tap] = 0.0
    if j_count == 1:
        for a in range(2):
            for c in range(c_lin):
                for tap in range(taps):
                    mixed[a, c, tap] = templates[0, a, c, tap]
    else:
        position = (math.log(max(abs_v, 1e-3)) - scalars[_S_ANCHOR0]) / scalars[_S_ANCHOR_STEP]
        position = min(max(position, 0.0), j_count - 1.0)
        for j in range(j_count):
            weight = max(1.0 - abs(position - j), 0.0)
            if weight > 0.0:
                for a in range(2):
                    for c in range(c_lin):
                        for tap in range(taps):
                            mixed[a, c, tap] += weight * templates[j, a, c, tap]

    # Convolution blocks, ping-ponging between the two buffers.
    src, dst = buf_a, buf_b
    for b in range(layout.shape[0]):
        _conv(
            src,
            layout[b, _B_C_IN],
            layout[b, _B_L_IN],
            conv_w,
            layout[b, _B_W_OFFSET],
            conv_b,
            layout[b, _B_B_OFFSET],
            layout[b, _B_C_OUT],
            layout[b, _B_KERNEL],
            layout[b, _B_STRIDE],
            layout[b, _B_L_OUT],
            dst,
        )
        src, dst = dst, src
    last = layout.shape[0] - 1
    flat = layout[last, _B_C_OUT] * layout[last, _B_L_OUT]
    for q in range(flat):
        zc_in[q] = src[q]
    zc_in[flat] = (cond_0 - cond_mean[0]) / cond_std[0]
    zc_in[flat + 1] = (cond_1 - cond_mean[1]) / cond_std[1]
    zc_in[flat + 2] = (cond_2 - cond_mean[2]) / cond_std[2]
    for q in range(n_mf):
        zc_in[flat + n_cond + q] = (_f32(mf[i, q]) - mf_mean[q]) / mf_std[q]
    n_c = n_cond + n_mf
    _dense(zc_in, flat + n_c, w1, b1, hidden, True)
    n_hidden = b2.shape[0]
    _dense(hidden, n_hidden, w2, b2, zc, True)
    for q in range(n_c):
        zc[n_hidden + q] = zc_in[flat + q]
    _dense(zc, n_hidden + n_c, wh, bh, heads, False)

    # Angle: attention over the positions of the template's correlation.
    peak = -math.inf
    for p in range(positions):
        peak = max(peak, heads[4 + p])
    total = 0.0
    for p in range(positions):
        total += math.exp(heads[4 + p] - peak)
    half = taps // 2
    lin_c = 0.0
    lin_s = 0.0
    for p in range(positions):
        attention = math.exp(heads[4 + p] - peak) / total
        corr_c = 0.0
        corr_s = 0.0
        for tap in range(taps):
            s = p + tap - half
            if s < 0 or s >= positions:
                continue
            for c in range(c_lin):
                v = decimated[s, c]
                corr_c += mixed[0, c, tap] * v
                corr_s += mixed[1, c, tap] * v
        lin_c += corr_c * attention
        lin_s += corr_s * attention
    scale = math.exp(scalars[_S_LOG_SCALE])
    a_c = scale * (heads[1] + lin_c)
    a_s = scale * (heads[2] + lin_s)
    if flags[_F_MF]:
        gate = math.exp(min(max(heads[index[0]], -12.0), 4.0)) * max(math.expm1(_f32(mf[i, mf_columns[0]])), 0.0)
        a_c += gate * _f32(mf[i, mf_columns[1]])
        a_s += gate * _f32(mf[i, mf_columns[2]])
    if flags[_F_TEMPERATURE]:
        temperature = math.exp(min(max(heads[index[1]], -12.0), 4.0))
        a_c *= temperature
        a_s *= temperature
    norm = math.sqrt(a_c * a_c + a_s * a_s)
    n_zc = n_hidden + n_c
    for q in range(n_zc):
        size_in[q] = zc[q]
    size_in[n_zc] = math.log(math.sqrt(a_c * a_c + a_s * a_s + 1e-12))
    _dense(size_in, n_zc + 1, ws, bs, size, False)

    # Decoding and scores (LeakNet.decode, window_scores).
    logit = heads[0]
    score = _softplus(logit)
    selection = score
    if flags[_F_CENTRING]:
        centred = score + _log_sigmoid(heads[index[2]])
        selection = centred
        if not flags[_F_SELECTION_ONLY]:
            score = centred
    phi = math.atan2(a_s, a_c) % _TWO_PI
    if phi >= _TWO_PI:  # a tiny negative angle rounds up to 2 pi
        phi = 0.0
    out[0, i] = logit
    out[1, i] = 1.0 / (1.0 + math.exp(-logit))
    out[2, i] = phi
    out[3, i] = norm
    out[4, i] = math.exp(size[0] * size_std[0] + size_mean[0])
    out[5, i] = math.exp(size[1] * size_std[1] + size_mean[1])
    out[6, i] = heads[3] * w
    out[7, i] = score
    out[8, i] = selection


@numba.njit(cache=True)
def _rows(start, stop, forces, speed, pressure, mf, net, out):
    """Rows ``start:stop`` with one set of scratch arrays, one :func:`_row` each."""
    (
        conv_w,
        conv_b,
        layout,
        w1,
        b1,
        w2,
        b2,
        wh,
        bh,
        ws,
        bs,
        dec_w,
        dec_stride,
        dec_pad,
        templates,
        positions,
        input_scale,
        cond_mean,
        cond_std,
        mf_mean,
        mf_std,
        size_mean,
        size_std,
        scalars,
        flags,
        index,
        mf_columns,
        scratch_size,
    ) = net
    n_c = cond_mean.shape[0] + mf_mean.shape[0]
    n_hidden = b2.shape[0]
    buf_a = np.empty(scratch_size)
    buf_b = np.empty(scratch_size)
    mixed = np.empty((2, dec_w.shape[2], templates.shape[3]))
    decimated = np.empty((positions, dec_w.shape[2]))
    zc_in = np.empty(w1.shape[0])
    hidden = np.empty(b1.shape[0])
    zc = np.empty(n_hidden + n_c)
    heads = np.empty(bh.shape[0])
    size_in = np.empty(n_hidden + n_c + 1)
    size = np.empty(bs.shape[0])
    for i in range(start, stop):
        _row(
            i,
            forces,
            speed,
            pressure,
            mf,
            conv_w,
            conv_b,
            layout,
            w1,
            b1,
            w2,
            b2,
            wh,
            bh,
            ws,
            bs,
            dec_w,
            dec_stride,
            dec_pad,
            templates,
            positions,
            input_scale,
            cond_mean,
            cond_std,
            mf_mean,
            mf_std,
            size_mean,
            size_std,
            scalars,
            flags,
            index,
            mf_columns,
            buf_a,
            buf_b,
            mixed,
            decimated,
            zc_in,
            hidden,
            zc,
            heads,
            size_in,
            size,
            out,
        )


@numba.njit(cache=True)
def _forward_serial(forces, speed, pressure, mf, net, out):
    """Every row on the calling thread."""
    _rows(0, forces.shape[0], forces, speed, pressure, mf, net, out)


# Rows per thread task of the parallel pass (each task allocates its own scratch).
_TASK_ROWS = 16


@numba.njit(cache=True, parallel=True)
def _forward_parallel(forces, speed, pressure, mf, net, out):
    """Rows in tasks of ``_TASK_ROWS`` over numba's threads (each row's bits as in the serial pass)."""
    n = forces.shape[0]
    for task in numba.prange((n + _TASK_ROWS - 1) // _TASK_ROWS):
        _rows(task * _TASK_ROWS, min(n, (task + 1) * _TASK_ROWS), forces, speed, pressure, mf, net, out)


__all__ = ["PARALLEL_MIN_ROWS", "CompiledLeakNet"]
