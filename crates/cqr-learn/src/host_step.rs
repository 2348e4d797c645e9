//! The offline training step with the networks' forward and backward passes written out on
//! the host.
//!
//! [`Learner::train_step`](crate::Learner::train_step) is the loss's gradient followed by the
//! optimiser step — [`reference::autodiff_step`](crate::reference::autodiff_step) through burn's
//! autodiff — computed on the host, in a different order for speed:
//!
//! 1. every parameter is taken out of its module (zero-copy: the module held the only
//!    reference to the buffer), so the step reads and writes the weights in place;
//! 2. the MLPs run forward on [`crate::matmul`] (one fixed FMA chain per output element,
//!    the same bits on every CPU) — the bias is the initial value of each output,
//!    the product is accumulated onto it, ReLU is applied in place — once for Ẑ(o′) with the
//!    target weights and once for Z(o) with the online weights, keeping each layer's output;
//! 3. the loss and its gradient `∂L/∂Z` are computed on the host too
//!    ([`OfflineLoss::host_forward_backward`], `loss/host.rs`): any [`OfflineLoss`] (DQN,
//!    CQL, QR-DQN, CQR; independent or VDN; every convention), term by term the arithmetic of
//!    [`reference::loss_at`](crate::reference::loss_at), whose burn autodiff it is tested
//!    against;
//! 4. the backward pass runs by hand: `∂W = Xᵀ·∂Y`, `∂b = Σ_rows ∂Y`, `∂X = ∂Y·Wᵀ` masked by
//!    the ReLU (an output > 0), with transposes expressed as strides, not copies;
//! 5. clipping, Adam and the Polyak update run on the same host slices
//!    ([`Optimiser::clip_coefficients`], [`Optimiser::adam_slice`]), and the parameters are
//!    handed back to the modules, again without a copy.
//!
//! The result equals the autodiff path up to float rounding; the unit test below checks the gradients and
//! `tests/training.rs` the whole step against it. Every buffer lives in a [`Scratch`] kept
//! between steps, so a step allocates only a few short vectors. [`mlp_forward`] also
//! serves batched action selection ([`Policy`](crate::Policy)).

use burn::module::{Param, ParamId, ParamMapper};
use burn::nn::Linear;
use burn::prelude::*;

use crate::batch::Batch;
use crate::loss::host::{HostLossInput, HostLossScratch};
use crate::loss::{LossValues, OfflineLoss};
use crate::matmul::{Mat, matmul};
use crate::optim::{Optimiser, f32s, f32s_mut, sum_squares, to_data};
use crate::qnet::{AgentNets, QNet};

/// One parameter tensor taken out of its module: its id, its data on the host and what is
/// needed to put it back.
struct HostParam<const D: usize> {
    id: ParamId,
    data: TensorData,
    mapper: ParamMapper<Tensor<D>>,
    device: Device,
}

impl<const D: usize> HostParam<D> {
    fn take(p: Param<Tensor<D>>) -> Self {
        let (id, tensor, mapper) = p.consume();
        let device = tensor.device();
        Self {
            id,
            data: to_data(tensor),
            mapper,
            device,
        }
    }

    fn values(&self) -> &[f32] {
        f32s(&self.data)
    }

    fn values_mut(&mut self) -> &mut [f32] {
        f32s_mut(&mut self.data)
    }

    /// Back into a parameter (zero-copy), trainable when it lives on an autodiff device.
    fn into_param(self, trainable: bool) -> Param<Tensor<D>> {
        let t = Tensor::<D>::from_data(self.data, &self.device);
        if trainable {
            Param::initialized(self.id, t).set_require_grad(true)
        } else {
            Param::from_mapped_value(self.id, t, self.mapper)
        }
    }
}

/// One affine layer on the host.
struct HostLayer {
    weight: HostParam<2>,
    bias: HostParam<1>,
    fan_in: usize,
    fan_out: usize,
}

/// One agent's network on the host.
struct HostNet {
    layers: Vec<HostLayer>,
    num_actions: usize,
    quantiles: usize,
}

impl HostNet {
    /// Takes the parameters out of `net`, whose layers all have a bias (the caller checks).
    fn take(net: QNet) -> Self {
        let layers = net
            .layers
            .into_iter()
            .map(|l| {
                let [fan_in, fan_out] = l.weight.dims();
                let bias = l.bias.expect("take_all admits only layers with a bias");
                HostLayer {
                    weight: HostParam::take(l.weight),
                    bias: HostParam::take(bias),
                    fan_in,
                    fan_out,
                }
            })
            .collect();
        Self {
            layers,
            num_actions: net.num_actions,
            quantiles: net.quantiles,
        }
    }

    fn into_net(self, trainable: bool) -> QNet {
        QNet {
            layers: self
                .layers
                .into_iter()
                .map(|l| Linear {
                    weight: l.weight.into_param(trainable),
                    bias: Some(l.bias.into_param(trainable)),
                })
                .collect(),
            num_actions: self.num_actions,
            quantiles: self.quantiles,
        }
    }

    /// Its layers as slices.
    fn layers(&self) -> Vec<Layer<'_>> {
        self.layers
            .iter()
            .map(|l| Layer {
                weight: l.weight.values(),
                bias: l.bias.values(),
                fan_in: l.fan_in,
                fan_out: l.fan_out,
            })
            .collect()
    }

    /// Forward pass on `rows` inputs `x`; see [`mlp_forward`].
    fn forward(&self, x: &[f32], rows: usize, outs: &mut Vec<Vec<f32>>) {
        mlp_forward(&self.layers(), x, rows, outs);
    }

    /// Backward pass of [`forward`](Self::forward) on input `x` with its saved `outs`, from
    /// `dy` = ∂L/∂output (overwritten: it is the running ∂L/∂(layer output)). Writes every
    /// layer's (∂W, ∂b) into `grads`.
    fn backward(
        &self,
        x: &[f32],
        rows: usize,
        outs: &[Vec<f32>],
        dy: &mut Vec<f32>,
        dx: &mut Vec<f32>,
        grads: &mut Vec<(Vec<f32>, Vec<f32>)>,
    ) {
        grads.resize_with(self.layers.len(), Default::default);
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let (fi, fo) = (layer.fan_in, layer.fan_out);
            let input: &[f32] = if l == 0 { x } else { &outs[l - 1] };
            let (gw, gb) = &mut grads[l];
            // ∂W (fan_in × fan_out) = inputᵀ (fan_in × rows) · ∂Y (rows × fan_out)
            gw.resize(fi * fo, 0.0);
            matmul(
                gw,
                Mat::rows(input, rows, fi).t(),
                Mat::rows(dy, rows, fo),
                false,
            );
            // ∂b = Σ_rows ∂Y
            gb.clear();
            gb.resize(fo, 0.0);
            for row in dy.chunks_exact(fo) {
                for (g, &d) in gb.iter_mut().zip(row) {
                    *g += d;
                }
            }
            if l > 0 {
                // ∂X (rows × fan_in) = ∂Y (rows × fan_out) · Wᵀ (fan_out × fan_in), then the
                // ReLU's mask: its output (the input here) is > 0 where the gradient passes.
                dx.clear();
                dx.resize(rows * fi, 0.0);
                matmul(
                    dx,
                    Mat::rows(dy, rows, fo),
                    Mat::rows(layer.weight.values(), fi, fo).t(),
                    false,
                );
                for (d, &h) in dx.iter_mut().zip(input) {
                    *d = if h <= 0.0 { 0.0 } else { *d };
                }
                std::mem::swap(dy, dx);
            }
        }
    }
}

/// One affine layer's parameters as slices: `weight` row-major `fan_in × fan_out`, `bias`
/// of length `fan_out`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Layer<'a> {
    pub weight: &'a [f32],
    pub bias: &'a [f32],
    pub fan_in: usize,
    pub fan_out: usize,
}

/// Forward pass of an MLP (ReLU between layers) on `rows` inputs `x` (`rows × fan_in₀`,
/// row-major). `outs[l]` receives layer `l`'s output (after ReLU for the hidden layers); the
/// last is the network output, `rows × fan_out` of the last layer. Each output starts as the
/// bias and the product is accumulated onto it (the sums of burn's matmul-then-add).
pub(crate) fn mlp_forward(layers: &[Layer], x: &[f32], rows: usize, outs: &mut Vec<Vec<f32>>) {
    outs.resize_with(layers.len(), Vec::new);
    let last = layers.len() - 1;
    for (l, layer) in layers.iter().enumerate() {
        let (before, after) = outs.split_at_mut(l);
        let input: &[f32] = if l == 0 { x } else { &before[l - 1] };
        let out = &mut after[0];
        out.clear();
        for _ in 0..rows {
            out.extend_from_slice(layer.bias);
        }
        // out (rows × fan_out) += input (rows × fan_in) · W (fan_in × fan_out)
        matmul(
            out,
            Mat::rows(input, rows, layer.fan_in),
            Mat::rows(layer.weight, layer.fan_in, layer.fan_out),
            true,
        );
        if l < last {
            // ReLU as burn's: x ≤ 0 → 0 (a NaN stays NaN); a select, not a branch, so the
            // loop vectorises
            for v in out.iter_mut() {
                *v = if *v <= 0.0 { 0.0 } else { *v };
            }
        }
    }
}

/// Runs `f` on the layers of `net` taken out of their modules to the host without a copy
/// (as [`step`] does), then puts them back, trainable (the online networks that train in
/// place between two uses; a frozen copy is never read this way). `None`, with `net`
/// unchanged, when a layer has no bias (never built by this crate). What acting reads
/// between two training steps: the weights change every step, so a kept copy would be as
/// dear as the copy it saves.
pub(crate) fn with_host_layers<R>(net: &mut QNet, f: impl FnOnce(&[Layer]) -> R) -> Option<R> {
    if net.layers.iter().any(|l| l.bias.is_none()) {
        return None;
    }
    let placeholder = QNet {
        layers: Vec::new(),
        num_actions: net.num_actions,
        quantiles: net.quantiles,
    };
    let host = HostNet::take(std::mem::replace(net, placeholder));
    let r = f(&host.layers());
    *net = host.into_net(true);
    Some(r)
}

/// Per-agent buffers kept between steps.
#[derive(Debug, Default)]
struct AgentScratch {
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    outs: Vec<Vec<f32>>,
    target_outs: Vec<Vec<f32>>,
    actions: Vec<i64>,
    dy: Vec<f32>,
    dx: Vec<f32>,
    grads: Vec<(Vec<f32>, Vec<f32>)>,
}

/// The buffers of [`step`], reused between steps.
#[derive(Debug, Default)]
pub(crate) struct Scratch {
    agents: Vec<AgentScratch>,
    reward: Vec<f32>,
    done: Vec<f32>,
    loss: HostLossScratch,
}

/// A tensor's values into `buf` (reusing its allocation).
fn read_into<const D: usize>(t: &Tensor<D>, buf: &mut Vec<f32>) {
    let data = t.clone().inner().into_data();
    buf.clear();
    buf.extend_from_slice(f32s(&data));
}

/// What one host step returns.
pub(crate) struct HostStep {
    pub online: AgentNets,
    pub target: AgentNets,
    pub loss: LossValues,
    pub grad_norm: Vec<f32>,
}

/// One training step on `batch`: loss and gradients at `online` bootstrapping from `target`,
/// global clip, Adam, Polyak update with rate `tau`. Gives the networks back unchanged (as
/// `Err`) if they are not all plain MLPs with biases.
pub(crate) fn step(
    loss: &OfflineLoss,
    optim: &mut Optimiser,
    scratch: &mut Scratch,
    (online, target): (AgentNets, AgentNets),
    batch: &Batch,
    tau: f64,
) -> HostStep {
    let (mut online, mut target) = take_all(online, target);
    let loss = gradients(loss, &online, &target, scratch, batch);
    let sq: Vec<f64> = scratch.agents[..online.len()]
        .iter()
        .map(|s| {
            s.grads
                .iter()
                .map(|(w, b)| sum_squares(w) + sum_squares(b))
                .sum::<f64>()
        })
        .collect();

    // ---- clip, Adam and Polyak on the host slices ----
    let (coefs, grad_norm) = optim.clip_coefficients(&sq);
    for (i, (net, tnet)) in online.iter_mut().zip(&mut target).enumerate() {
        let grads = &scratch.agents[i].grads;
        for ((layer, tlayer), (gw, gb)) in net.layers.iter_mut().zip(&mut tnet.layers).zip(grads) {
            let (w, tw) = (&mut layer.weight, &mut tlayer.weight);
            optim.adam_slice(
                w.id,
                w.values_mut(),
                gw,
                coefs[i],
                Some((tw.values_mut(), tau)),
            );
            let (b, tb) = (&mut layer.bias, &mut tlayer.bias);
            optim.adam_slice(
                b.id,
                b.values_mut(),
                gb,
                coefs[i],
                Some((tb.values_mut(), tau)),
            );
        }
    }
    let step = HostStep {
        online: AgentNets {
            nets: online.into_iter().map(|n| n.into_net(true)).collect(),
        },
        target: AgentNets {
            nets: target.into_iter().map(|n| n.into_net(false)).collect(),
        },
        loss,
        grad_norm,
    };
    // The fresh trainable leaves are recorded by burn's autodiff, last step's are dead and
    // only a backward would sweep them: sweep here (this step runs none).
    crate::device::release_autodiff_records();
    step
}

/// The loss of `batch` at `online` bootstrapping from `target`, with each agent's
/// per-layer gradients (∂W, ∂b) left in `scratch.agents[i].grads`.
fn gradients(
    loss: &OfflineLoss,
    online: &[HostNet],
    target: &[HostNet],
    scratch: &mut Scratch,
    batch: &Batch,
) -> LossValues {
    forward_loss(loss, online, target, scratch, batch, true)
}

/// The loss of `batch` at `params` bootstrapping from `target` as numbers only (a
/// validation loss, a MAML objective): the forward passes and the loss on the host, as in
/// [`step`], no backward. `None` when the networks are not all plain MLPs with biases.
pub(crate) fn loss_values(
    loss: &OfflineLoss,
    params: &AgentNets,
    target: &AgentNets,
    batch: &Batch,
) -> LossValues {
    let (online, target) = take_all(params.clone(), target.clone());
    let mut scratch = Scratch::default();
    forward_loss(loss, &online, &target, &mut scratch, batch, false)
}

/// The forward passes and the loss of [`gradients`]; the backward through the MLPs only
/// when `backward`.
fn forward_loss(
    loss: &OfflineLoss,
    online: &[HostNet],
    target: &[HostNet],
    scratch: &mut Scratch,
    batch: &Batch,
    backward: bool,
) -> LossValues {
    let rows = batch.len();
    scratch.agents.resize_with(online.len(), Default::default);
    read_into(&batch.reward, &mut scratch.reward);
    read_into(&batch.done, &mut scratch.done);

    // ---- forward: Ẑ(o′) with θ̂, Z(o) with θ ----
    for (i, (net, tnet)) in online.iter().zip(target).enumerate() {
        let s = &mut scratch.agents[i];
        read_into(&batch.obs[i], &mut s.obs);
        read_into(&batch.next_obs[i], &mut s.next_obs);
        let actions = batch.actions[i].clone().into_data().convert::<i64>();
        s.actions.clear();
        s.actions.extend(actions.iter::<i64>());
        tnet.forward(&s.next_obs, rows, &mut s.target_outs);
        net.forward(&s.obs, rows, &mut s.outs);
    }

    // ---- the loss and ∂L/∂Z on the host ----
    let net = &online[0];
    let mut dz: Vec<Vec<f32>> = scratch
        .agents
        .iter_mut()
        .map(|s| std::mem::take(&mut s.dy))
        .collect();
    let input = HostLossInput {
        z: scratch.agents.iter().map(|s| last(&s.outs)).collect(),
        z_next: scratch
            .agents
            .iter()
            .map(|s| last(&s.target_outs))
            .collect(),
        actions: scratch
            .agents
            .iter()
            .map(|s| s.actions.as_slice())
            .collect(),
        reward: &scratch.reward,
        done: &scratch.done,
        rows,
        quantiles: net.quantiles,
        num_actions: net.num_actions,
    };
    let values = loss.host_forward_backward(&input, &mut scratch.loss, &mut dz);

    // ---- backward through each MLP, by hand ----
    for (i, (net, dy)) in online.iter().zip(dz).enumerate() {
        let s = &mut scratch.agents[i];
        s.dy = dy;
        if backward {
            net.backward(&s.obs, rows, &s.outs, &mut s.dy, &mut s.dx, &mut s.grads);
        }
    }
    values
}

/// A network's output: the last layer's.
fn last(outs: &[Vec<f32>]) -> &[f32] {
    outs.last().expect("at least one layer")
}

/// The mean over `batches` of the gradient of the loss at `params` bootstrapping from
/// `target` — forward and backward on the host as in [`step`], no optimiser step — and the
/// mean loss values. The gradient comes back per agent and parameter tensor in the networks'
/// visiting order (agent, layer, weight then bias; a weight `fan_in × fan_out` row-major),
/// summed over the batches in their order in f32 and scaled by 1/len. `None` when the
/// networks are not all plain MLPs with biases (the caller takes the autodiff path).
pub(crate) fn mean_gradient(
    loss: &OfflineLoss,
    params: &AgentNets,
    target: &AgentNets,
    batches: &[Batch],
    scratch: &mut Scratch,
) -> (Vec<Vec<f32>>, LossValues) {
    // Clones share the buffers, so taking them copies the values once (not per batch).
    let (online, target) = take_all(params.clone(), target.clone());
    let mut sum: Vec<Vec<f32>> = Vec::new();
    let mut values = LossValues::default();
    for batch in batches {
        let v = gradients(loss, &online, &target, scratch, batch);
        values.total += v.total;
        values.td += v.td;
        values.conservative += v.conservative;
        let grads = scratch.agents[..online.len()]
            .iter()
            .flat_map(|s| s.grads.iter().flat_map(|(w, b)| [w, b]));
        if sum.is_empty() {
            sum = grads.cloned().collect();
        } else {
            for (acc, g) in sum.iter_mut().zip(grads) {
                for (a, &x) in acc.iter_mut().zip(g) {
                    *a += x;
                }
            }
        }
    }
    let k = batches.len().max(1) as f32;
    if batches.len() > 1 {
        for acc in &mut sum {
            acc.iter_mut().for_each(|a| *a /= k);
        }
    }
    values.total /= k;
    values.td /= k;
    values.conservative /= k;
    (sum, values)
}

/// Both sets of networks on the host.
///
/// # Panics
/// If a layer has no bias, or the two sets differ in shape: never so for the networks this
/// crate builds ([`AgentNets::init`], a checkpoint's, a [`Learner`](crate::Learner)'s, which
/// refuses others).
fn take_all(online: AgentNets, target: AgentNets) -> (Vec<HostNet>, Vec<HostNet>) {
    assert!(
        online.every_layer_has_a_bias() && target.every_layer_has_a_bias(),
        "the host step needs a bias in every layer"
    );
    assert!(
        online.config() == target.config() && online.agents() == target.agents(),
        "online and target networks share one shape"
    );
    let take = |n: AgentNets| -> Vec<HostNet> { n.nets.into_iter().map(HostNet::take).collect() };
    (take(online), take(target))
}

#[cfg(test)]
mod tests {
    use burn::optim::GradientsParams;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;
    use uav_env::Transitions;

    use super::*;
    use crate::loss::{LossConfig, LossConvention, LossKind, Mixer, TdLoss};
    use crate::optim::detached;
    use crate::qnet::QNetConfig;
    use crate::reference::gradients_at;
    use crate::trainer::train_device;

    /// Random transitions with observations of both signs (so ReLUs switch both ways),
    /// some episodes ending (done = 1) and few actions (so argmax ties and repeats occur).
    fn data(agents: usize, obs: usize, actions: u32, rows: usize, seed: u64) -> Transitions {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut t = Transitions::with_capacity(agents, obs, rows);
        for _ in 0..rows {
            for _ in 0..agents {
                t.obs
                    .extend((0..obs).map(|_| rng.random_range(-2.0f32..2.0)));
                t.next_obs
                    .extend((0..obs).map(|_| rng.random_range(-2.0f32..2.0)));
                t.actions.push(rng.random_range(0..actions));
                t.power_w.push(0.0);
                t.in_risk.push(0);
                t.penalty.push(0);
                t.served.push(-1);
            }
            t.reward.push(rng.random_range(-3.0f32..1.0));
            t.done.push(u8::from(rng.random_bool(0.2)));
        }
        t
    }

    /// The host gradients equal burn autodiff's through the whole network, for every loss,
    /// both mixers, 1–3 agents and several shapes.
    #[test]
    fn host_gradients_match_autodiff() {
        let device = train_device();
        let shapes: [(usize, usize, Vec<usize>, usize); 4] = [
            (5, 4, vec![16], 7),
            (3, 6, vec![24, 8], 1),
            (7, 3, vec![12, 12, 5], 13),
            (12, 55, vec![32, 32], 64),
        ];
        let mut case = 0u64;
        for kind in [LossKind::Dqn, LossKind::Cql, LossKind::QrDqn, LossKind::Cqr] {
            for mixer in [Mixer::Independent, Mixer::Vdn] {
                for (agents, (obs, actions, hidden, rows)) in [1usize, 2, 3]
                    .into_iter()
                    .zip(shapes.iter().cycle().skip(case as usize % 4))
                {
                    case += 1;
                    let quantiles = if kind.is_distributional() { 4 } else { 1 };
                    let cfg = QNetConfig {
                        obs_dim: *obs,
                        num_actions: *actions,
                        quantiles,
                        hidden: hidden.clone(),
                    };
                    let online = AgentNets::init(&cfg, agents, case, &device).unwrap();
                    let target =
                        detached(&AgentNets::init(&cfg, agents, case + 99, &device).unwrap());
                    let d = data(agents, *obs, *actions as u32, *rows, case);
                    let batch = Batch::all(&d, &device);
                    // Every convention and TD kernel comes round (case cycles through them).
                    let mut lc = LossConfig::new(kind, mixer);
                    lc.convention = LossConvention::ALL[case as usize % 3];
                    lc.td_loss = TdLoss::ALL[case as usize % 2];
                    let loss = lc.init(quantiles).unwrap();

                    let (mut reference, ref_values) = gradients_at(&loss, &online, &target, &batch);
                    let take = |n: &AgentNets| -> Vec<HostNet> {
                        n.nets.iter().cloned().map(HostNet::take).collect()
                    };
                    let mut scratch = Scratch::default();
                    let values =
                        gradients(&loss, &take(&online), &take(&target), &mut scratch, &batch);
                    let what = format!(
                        "{kind:?}/{mixer:?}, {} / {}, {agents} agents, {cfg:?}, B = {rows}",
                        lc.convention, lc.td_loss
                    );
                    let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * (1.0 + b.abs());
                    assert!(
                        close(values.total, ref_values.total),
                        "{what}: {values:?} vs {ref_values:?}"
                    );
                    assert!(close(values.td, ref_values.td), "{what}");
                    assert!(
                        close(values.conservative, ref_values.conservative),
                        "{what}"
                    );
                    for (i, net) in online.nets.iter().enumerate() {
                        for (l, layer) in net.layers.iter().enumerate() {
                            let (gw, gb) = &scratch.agents[i].grads[l];
                            let rw = grad_of::<2>(&mut reference, layer.weight.id);
                            let rb = grad_of::<1>(&mut reference, layer.bias.as_ref().unwrap().id);
                            for (name, host, reference) in [("W", gw, rw), ("b", gb, rb)] {
                                assert_eq!(host.len(), reference.len(), "{what}");
                                let scale = reference.iter().map(|x| x * x).sum::<f32>().sqrt();
                                let err = host
                                    .iter()
                                    .zip(&reference)
                                    .map(|(h, r)| (h - r) * (h - r))
                                    .sum::<f32>()
                                    .sqrt();
                                assert!(
                                    err <= 1e-5 * scale + 1e-7,
                                    "{what}: agent {i} layer {l} ∂{name}: ‖Δ‖ {err:e} vs ‖g‖ {scale:e}"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// The gradient-only host path (what MAML's whole-set gradients use) equals the mean of
    /// `gradients_at` over the batches, to 1e-5 relative, for every loss and both mixers.
    #[test]
    fn mean_gradient_matches_the_mean_of_autodiff_gradients() {
        use crate::maml::ParamVec;
        let device = train_device();
        for (case, kind) in [LossKind::Dqn, LossKind::Cql, LossKind::QrDqn, LossKind::Cqr]
            .into_iter()
            .enumerate()
        {
            for mixer in [Mixer::Independent, Mixer::Vdn] {
                let quantiles = if kind.is_distributional() { 3 } else { 1 };
                let cfg = QNetConfig {
                    obs_dim: 4,
                    num_actions: 5,
                    quantiles,
                    hidden: vec![16, 8],
                };
                let agents = 2;
                let theta = AgentNets::init(&cfg, agents, 5 + case as u64, &device).unwrap();
                let target = detached(&theta);
                let d = data(agents, 4, 5, 50, 40 + case as u64);
                // Three minibatches, the last one short.
                let batches: Vec<Batch> = [0..20usize, 20..40, 40..50]
                    .into_iter()
                    .map(|r| Batch::from_rows(&d, &r.collect::<Vec<_>>(), &device))
                    .collect();
                let mut lc = LossConfig::new(kind, mixer);
                lc.convention = LossConvention::ALL[case % 3];
                let loss = lc.init(quantiles).unwrap();
                let mut expected: Option<ParamVec> = None;
                let mut total = 0f32;
                for b in &batches {
                    let (g, v) = gradients_at(&loss, &theta, &target, b);
                    let g = ParamVec::from_grads(&theta, &g);
                    total += v.total;
                    match expected.as_mut() {
                        Some(e) => e.add_scaled(1.0, &g),
                        None => expected = Some(g),
                    }
                }
                let mut expected = expected.unwrap();
                expected.scale(1.0 / 3.0);
                let (host, values) =
                    mean_gradient(&loss, &theta, &target, &batches, &mut Scratch::default());
                let host = ParamVec::from_host(&theta, host).to_host();
                let expected = expected.to_host();
                let scale = expected.iter().map(|x| x * x).sum::<f32>().sqrt();
                let err = host
                    .iter()
                    .zip(&expected)
                    .map(|(h, r)| (h - r) * (h - r))
                    .sum::<f32>()
                    .sqrt();
                assert_eq!(host.len(), expected.len());
                assert!(
                    err <= 1e-5 * scale,
                    "{kind:?}/{mixer:?}: {err:e} vs {scale:e}"
                );
                let t = total / 3.0;
                assert!((values.total - t).abs() <= 1e-5 * (1.0 + t.abs()));
            }
        }
    }

    fn grad_of<const D: usize>(grads: &mut GradientsParams, id: ParamId) -> Vec<f32> {
        grads
            .remove::<D>(id)
            .expect("every parameter has a gradient")
            .inner()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap()
    }
}
