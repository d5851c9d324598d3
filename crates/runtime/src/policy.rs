//! Stateful policies: the window of the last K timesteps, and the policies that run a model
//! over it (one episode in caller memory, one that owns its memory, a batch of episodes).

use crate::forward::{Buffers, Carried, Context, PackRef, Pass};
use crate::kernels::Kernel;
use crate::model::Model;
use crate::plan::Plan;
use crate::Config;
use crate::Error;

/// What a [`Window`] holds per timestep and how many timesteps: a model's sizes, and how its
/// return token is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowShape {
    /// Observation size.
    pub state_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// Timesteps kept (the model's K).
    pub context: usize,
    /// Rows of the model's timestep embedding: later timesteps reuse the last.
    pub max_ep_len: usize,
    /// The model's [`Config::return_horizon`] (0: the classic return-to-go).
    pub return_horizon: usize,
    /// The model's [`Config::return_scale`] (with a horizon, the largest rate asked for).
    pub return_scale: f32,
}

impl From<&Config> for WindowShape {
    fn from(c: &Config) -> WindowShape {
        WindowShape {
            state_dim: c.state_dim,
            act_dim: c.act_dim,
            context: c.context,
            max_ep_len: c.max_ep_len,
            return_horizon: c.return_horizon,
            return_scale: c.return_scale,
        }
    }
}

/// The last K timesteps of an episode, as the model reads them, in memory `M` (f32 values)
/// and `T` (timesteps): `&mut [f32]` and `&mut [u32]` on a microcontroller, `Vec`s with
/// `alloc`.
///
/// Each step [`Window::push`]es the observation (and the return token: the return-to-go,
/// the target decremented by every reward so far, or with a return horizon the rate that
/// return-to-go needs over the steps left, see [`crate::return_token`]), the model reads
/// [`Window::context`], and
/// [`Window::record`] keeps the action it chose. When the window is full, the oldest
/// timestep slides out. Timesteps past the model's `max_ep_len` reuse its last embedding row.
#[derive(Debug, Clone)]
pub struct Window<M, T> {
    memory: M,
    timesteps: T,
    state_dim: usize,
    act_dim: usize,
    context: usize,
    max_ep_len: usize,
    return_horizon: usize,
    return_scale: f32,
    len: usize,
    step: u32,
    /// Timesteps that slid out of the window since the episode began.
    slid: u64,
    return_to_go: f32,
}

impl<M: AsRef<[f32]> + AsMut<[f32]>, T: AsRef<[u32]> + AsMut<[u32]>> Window<M, T> {
    /// f32 values of memory a window of `shape` needs.
    pub fn memory_len(shape: WindowShape) -> usize {
        shape.context * (shape.state_dim + shape.act_dim + 1)
    }

    /// A window of `shape` in `memory` ([`Window::memory_len`] values) and `timesteps`
    /// (K values), conditioned on `target_return`. `max_ep_len` must be at least 1.
    pub fn new(
        shape: WindowShape,
        memory: M,
        timesteps: T,
        target_return: f32,
    ) -> Result<Self, Error> {
        let config = shape;
        let needed = Self::memory_len(shape);
        let got = memory.as_ref().len();
        if got < needed {
            return Err(Error::ScratchTooSmall { needed, got });
        }
        if config.max_ep_len == 0 {
            return Err(Error::BadInput("max_ep_len must be at least 1"));
        }
        if timesteps.as_ref().len() < config.context {
            return Err(Error::BadInput("timesteps must hold K values"));
        }
        if !target_return.is_finite() {
            return Err(Error::NonFiniteInput);
        }
        Ok(Window {
            memory,
            timesteps,
            state_dim: config.state_dim,
            act_dim: config.act_dim,
            context: config.context,
            max_ep_len: config.max_ep_len,
            return_horizon: config.return_horizon,
            return_scale: config.return_scale,
            len: 0,
            step: 0,
            slid: 0,
            return_to_go: target_return,
        })
    }

    /// Starts a new episode conditioned on `target_return`; a NaN or infinite target is
    /// refused and leaves the window as it was.
    pub fn reset(&mut self, target_return: f32) -> Result<(), Error> {
        if !target_return.is_finite() {
            return Err(Error::NonFiniteInput);
        }
        self.len = 0;
        self.step = 0;
        self.slid = 0;
        self.return_to_go = target_return;
        Ok(())
    }

    /// The return-to-go of the last pushed step (before any push: the target).
    pub fn return_to_go(&self) -> f32 {
        self.return_to_go
    }

    /// Timesteps in the window.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing was pushed since the start of the episode.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Offsets of the states, actions and returns in memory.
    fn regions(&self) -> (usize, usize, usize) {
        let actions = self.context * self.state_dim;
        let returns = actions + self.context * self.act_dim;
        (0, actions, returns)
    }

    /// Appends `observation` as the newest timestep; `last_reward` is what the previous
    /// action earned (ignored on an episode's first step). Its action is zero until
    /// [`Window::record`].
    pub fn push(&mut self, observation: &[f32], last_reward: f32) -> Result<(), Error> {
        let (sd, ad, k) = (self.state_dim, self.act_dim, self.context);
        if observation.len() != sd {
            return Err(Error::BadInput(
                "the observation must hold state_dim values",
            ));
        }
        if !last_reward.is_finite() || observation.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFiniteInput);
        }
        let rtg = if self.step > 0 {
            self.return_to_go - last_reward
        } else {
            self.return_to_go
        };
        let (s0, a0, r0) = self.regions();
        let memory = self.memory.as_mut();
        let timesteps = self.timesteps.as_mut();
        if self.len == k {
            memory.copy_within(s0 + sd..a0, s0);
            memory.copy_within(a0 + ad..r0, a0);
            memory.copy_within(r0 + 1..r0 + k, r0);
            timesteps.copy_within(1..k, 0);
            self.len -= 1;
            self.slid += 1;
        }
        let i = self.len;
        memory[s0 + i * sd..s0 + (i + 1) * sd].copy_from_slice(observation);
        memory[a0 + i * ad..a0 + (i + 1) * ad].fill(0.0);
        memory[r0 + i] = crate::return_token(
            rtg,
            self.step,
            self.return_horizon,
            self.max_ep_len,
            self.return_scale,
        );
        timesteps[i] = self.step.min(self.max_ep_len as u32 - 1);
        self.len = i + 1;
        self.step = self.step.saturating_add(1);
        self.return_to_go = rtg;
        Ok(())
    }

    /// The context the model reads: every timestep in the window, oldest first.
    pub fn context(&self) -> Context<'_> {
        let (sd, ad, n) = (self.state_dim, self.act_dim, self.len);
        let (s0, a0, r0) = self.regions();
        let memory = self.memory.as_ref();
        Context {
            states: &memory[s0..s0 + n * sd],
            actions: &memory[a0..a0 + n * ad],
            returns_to_go: &memory[r0..r0 + n],
            timesteps: &self.timesteps.as_ref()[..n],
        }
    }

    /// The episode's index of the window's first token (three per timestep): where a
    /// [`Carry`] finds the tokens it holds.
    fn first_token(&self) -> u64 {
        3 * self.slid
    }

    /// Tokens the model reads from the window (three per timestep, less the newest action).
    fn tokens(&self) -> usize {
        (3 * self.len).saturating_sub(1)
    }

    /// Keeps `action` as the newest timestep's action (the model reads it from the next step
    /// on). `action` holds `act_dim` values.
    pub fn record(&mut self, action: &[f32]) {
        let (ad, i) = (self.act_dim, self.len.saturating_sub(1));
        let (_, a0, _) = self.regions();
        self.memory.as_mut()[a0 + i * ad..a0 + (i + 1) * ad].copy_from_slice(action);
    }
}

/// Block 0's queries, keys and values of a window's tokens, kept from one step to the next
/// (in memory `M`): nothing in a window changes once pushed, so each step projects only its
/// three new tokens, not all `3K − 1`. The actions are the same bits as without it.
///
/// The window's rows lie in order from row `at`, which moves three rows down each step, and
/// go back to the top when the memory ends: a host's carry holds two windows of rows, so
/// that happens about every K steps; a board's holds one, and moves them every step.
#[derive(Debug, Clone)]
pub(crate) struct Carry<M> {
    memory: M,
    width: usize,
    /// The episode's index of the token in row `at`.
    first: u64,
    /// The row of the window's first token.
    at: usize,
    /// Rows from `at` that hold their token's projections.
    valid: usize,
}

impl<M: AsMut<[f32]>> Carry<M> {
    /// f32 values of memory a carry for `model` needs on a host: two windows of tokens.
    #[cfg(feature = "alloc")]
    pub(crate) fn memory_len(model: &Model<'_>) -> usize {
        2 * 3 * model.config().context * model.carry_width()
    }

    /// The least memory a carry works in, one window of tokens (on a board: its rows move
    /// back to the top every step).
    pub(crate) fn window_len(model: &Model<'_>) -> usize {
        (3 * model.config().context - 1) * model.carry_width()
    }

    /// An empty carry for `model` in `memory` (at least [`Carry::window_len`] values).
    pub(crate) fn new(model: &Model<'_>, memory: M) -> Carry<M> {
        Carry {
            memory,
            width: model.carry_width(),
            first: 0,
            at: 0,
            valid: 0,
        }
    }

    /// Forgets every token (a new episode).
    pub(crate) fn clear(&mut self) {
        self.valid = 0;
    }

    /// The projections for a context of `tokens` tokens starting at the episode's token
    /// `first`: the rows it still holds first, the rest to be computed.
    pub(crate) fn align(&mut self, first: u64, tokens: usize) -> Carried<'_> {
        let held = self.first..self.first + self.valid as u64;
        if held.contains(&first) {
            let dropped = (first - self.first) as usize;
            self.at += dropped;
            self.valid = (self.valid - dropped).min(tokens);
        } else {
            (self.at, self.valid) = (0, 0);
        }
        self.first = first;
        let w = self.width;
        let memory = self.memory.as_mut();
        if (self.at + tokens) * w > memory.len() {
            memory.copy_within(self.at * w..(self.at + self.valid) * w, 0);
            self.at = 0;
        }
        Carried {
            qkv: &mut memory[self.at * w..(self.at + tokens) * w],
            valid: self.valid,
        }
    }

    /// The pass after [`Carry::align`] filled all `tokens` rows.
    pub(crate) fn filled(&mut self, tokens: usize) {
        self.valid = tokens;
    }
}

/// Runs a model step by step over an episode, in memory the caller provides.
///
/// Each [`Policy::act`] pushes the observation into its [`Window`], runs the model on the
/// window and records the action it returns. Given [`Policy::carrying_memory_len`] values of
/// memory instead of [`Policy::memory_len`], it also keeps block 0's queries, keys and values
/// of the window's tokens from one step to the next and projects only the new ones: the same
/// actions, bit for bit, with fewer multiply-adds a step ([`Model::carried_macs_per_action`]).
#[derive(Debug)]
pub struct Policy<'m, 'b> {
    model: Model<'m>,
    plan: Plan,
    scratch: &'b mut [f32],
    window: Window<&'b mut [f32], &'b mut [u32]>,
    carry: Option<Carry<&'b mut [f32]>>,
}

impl<'m, 'b> Policy<'m, 'b> {
    /// f32 values of `memory` a policy for `model` needs: its scratch plus the window.
    pub fn memory_len(model: &Model<'_>) -> usize {
        model.scratch_len() + Window::<&mut [f32], &mut [u32]>::memory_len(model.config().into())
    }

    /// f32 values of `memory` a policy for `model` needs to carry block 0's projections
    /// from step to step: [`Policy::memory_len`] plus a window of rows (3K − 1 tokens of
    /// three attention widths each).
    pub fn carrying_memory_len(model: &Model<'_>) -> usize {
        Self::memory_len(model) + Carry::<&mut [f32]>::window_len(model)
    }

    /// A policy over `memory` ([`Policy::memory_len`] values, or
    /// [`Policy::carrying_memory_len`] to carry) and `timesteps` (K values), conditioned on
    /// `target_return`, using the fastest kernel of this CPU.
    pub fn new(
        model: Model<'m>,
        memory: &'b mut [f32],
        timesteps: &'b mut [u32],
        target_return: f32,
    ) -> Result<Self, Error> {
        let needed = Self::memory_len(&model);
        if memory.len() < needed {
            return Err(Error::ScratchTooSmall {
                needed,
                got: memory.len(),
            });
        }
        let carries = memory.len() >= Self::carrying_memory_len(&model);
        let (scratch, rest) = memory.split_at_mut(model.scratch_len());
        let (rest, carry) = rest.split_at_mut(needed - model.scratch_len());
        let window = Window::new(model.config().into(), rest, timesteps, target_return)?;
        let carry = carries.then(|| {
            let len = Carry::<&mut [f32]>::window_len(&model);
            Carry::new(&model, &mut carry[..len])
        });
        Ok(Policy {
            model,
            plan: Plan::new(Kernel::best()),
            scratch,
            window,
            carry,
        })
    }

    /// Whether this policy carries block 0's projections from step to step (its memory
    /// holds [`Policy::carrying_memory_len`] values).
    pub fn carries(&self) -> bool {
        self.carry.is_some()
    }

    /// Uses `kernel` for the matrix products (one whose scratch fits this policy's memory:
    /// every kernel's does unless it is the int8 mode). What the carry holds was computed by
    /// the other kernel, so it starts again.
    pub fn with_kernel(mut self, kernel: Kernel) -> Self {
        self.plan.kernel = kernel;
        if let Some(carry) = self.carry.as_mut() {
            carry.clear();
        }
        self
    }

    /// Starts a new episode conditioned on `target_return`; a NaN or infinite target is
    /// refused ([`Error::NonFiniteInput`]) and the policy keeps its episode.
    pub fn reset(&mut self, target_return: f32) -> Result<(), Error> {
        self.window.reset(target_return)?;
        if let Some(carry) = self.carry.as_mut() {
            carry.clear();
        }
        Ok(())
    }

    /// The return-to-go the last step was conditioned on (before any step: the target).
    pub fn return_to_go(&self) -> f32 {
        self.window.return_to_go()
    }

    /// The next action for `observation` into `action`; `last_reward` is the reward the
    /// previous action earned (ignored on the first step of an episode).
    pub fn act(
        &mut self,
        observation: &[f32],
        last_reward: f32,
        action: &mut [f32],
    ) -> Result<(), Error> {
        let runner = Runner {
            model: &self.model,
            plan: &self.plan,
            pack: None,
        };
        let buffers = Buffers {
            scratch: self.scratch,
            qscratch: &mut [],
        };
        let step = Step {
            observation,
            last_reward,
            action,
        };
        act_one(
            runner,
            (&mut self.window, self.carry.as_mut()),
            buffers,
            step,
        )
    }
}

/// What a step runs: the model, its plan and its packed weights (where packed).
struct Runner<'r, 'm> {
    model: &'r Model<'m>,
    plan: &'r Plan,
    pack: PackRef<'r>,
}

/// One step's observation, the reward the step before earned, and where its action goes.
struct Step<'s> {
    observation: &'s [f32],
    last_reward: f32,
    action: &'s mut [f32],
}

/// One step of one window: push, infer, record.
fn act_one<M, T, C>(
    runner: Runner<'_, '_>,
    (window, carry): (&mut Window<M, T>, Option<&mut Carry<C>>),
    buffers: Buffers<'_>,
    step: Step<'_>,
) -> Result<(), Error>
where
    M: AsRef<[f32]> + AsMut<[f32]>,
    T: AsRef<[u32]> + AsMut<[u32]>,
    C: AsMut<[f32]>,
{
    let Runner { model, plan, pack } = runner;
    let Step {
        observation,
        last_reward,
        action,
    } = step;
    if action.len() != model.config().act_dim {
        return Err(Error::BadInput(
            "the action buffer must hold act_dim values",
        ));
    }
    window.push(observation, last_reward)?;
    let ctx = window.context();
    match carry {
        Some(carry) => {
            let tokens = window.tokens();
            let carried = carry.align(window.first_token(), tokens);
            let mut carried = [carried];
            let pass = Pass {
                contexts: core::slice::from_ref(&ctx),
                carried: Some(&mut carried[..]),
            };
            // A pass that fails writes only rows the carry does not count.
            let ran = model.run(plan, pack, pass, buffers, action);
            if ran.is_ok() {
                carry.filled(tokens);
            }
            finish(window, ran, action)
        }
        None => {
            let ran = model.run(plan, pack, Pass::of(&[ctx]), buffers, action);
            finish(window, ran, action)
        }
    }
}

/// Records the step's action in the window: on success, and on an overflow too (the neutral
/// action it returned stands for the step, so the window stays in step with the episode).
fn finish<M, T>(
    window: &mut Window<M, T>,
    ran: Result<(), Error>,
    action: &[f32],
) -> Result<(), Error>
where
    M: AsRef<[f32]> + AsMut<[f32]>,
    T: AsRef<[u32]> + AsMut<[u32]>,
{
    if matches!(ran, Ok(()) | Err(Error::Overflow)) {
        window.record(action);
    }
    ran
}

#[cfg(feature = "alloc")]
mod owned {
    use alloc::vec;
    use alloc::vec::Vec;

    use super::{act_one, Buffers, Carry, Pass, Runner, Step, Window};
    use crate::forward::{Carried, Context};
    use crate::kernels::Kernel;
    use crate::model::Model;
    use crate::packed_model::PackedModel;
    use crate::plan::Plan;
    use crate::Error;

    type OwnedWindow = Window<Vec<f32>, Vec<u32>>;
    type OwnedCarry = Carry<Vec<f32>>;

    fn owned_carry(model: &Model<'_>) -> OwnedCarry {
        Carry::new(model, vec![0.0; OwnedCarry::memory_len(model)])
    }

    fn owned_window(model: &Model<'_>, target_return: f32) -> Result<OwnedWindow, Error> {
        let c = model.config();
        Window::new(
            c.into(),
            vec![0.0; OwnedWindow::memory_len(c.into())],
            vec![0; c.context],
            target_return,
        )
    }

    /// A [`super::Policy`] that allocates its own memory, for a plan of one context, with
    /// its weights packed for the plan's kernel ([`PackedModel`]).
    #[derive(Debug)]
    pub struct OwnedPolicy<'m> {
        model: PackedModel<'m>,
        scratch: Vec<f32>,
        qscratch: Vec<i8>,
        window: OwnedWindow,
        carry: OwnedCarry,
    }

    impl<'m> OwnedPolicy<'m> {
        /// A policy for `model` conditioned on `target_return`, with the fastest kernel.
        pub fn new(model: Model<'m>, target_return: f32) -> Result<Self, Error> {
            Self::with_plan(model, Plan::new(Kernel::best()), target_return)
        }

        /// A policy running `plan` (its batch size is ignored: one context).
        pub fn with_plan(model: Model<'m>, plan: Plan, target_return: f32) -> Result<Self, Error> {
            let model = PackedModel::new(model, plan.with_batch(1))?;
            let window = owned_window(model.model(), target_return)?;
            Ok(Self::from_parts(model, window))
        }

        /// Uses `kernel` for the matrix products (the weights packed again for it).
        pub fn with_kernel(self, kernel: Kernel) -> Result<Self, Error> {
            let plan = Plan {
                kernel,
                ..*self.model.plan()
            };
            let model = PackedModel::new(*self.model.model(), plan)?;
            Ok(Self::from_parts(model, self.window))
        }

        /// The policy of a packed model and a window, with the scratch its plan needs.
        fn from_parts(model: PackedModel<'m>, window: OwnedWindow) -> Self {
            OwnedPolicy {
                scratch: vec![0.0; model.scratch_len()],
                qscratch: vec![0; model.qscratch_len()],
                carry: owned_carry(model.model()),
                model,
                window,
            }
        }

        /// Starts a new episode conditioned on `target_return` (see [`super::Policy::reset`]).
        pub fn reset(&mut self, target_return: f32) -> Result<(), Error> {
            self.window.reset(target_return)?;
            self.carry.clear();
            Ok(())
        }

        /// See [`super::Policy::act`].
        pub fn act(
            &mut self,
            observation: &[f32],
            last_reward: f32,
            action: &mut [f32],
        ) -> Result<(), Error> {
            let runner = Runner {
                model: self.model.model(),
                plan: self.model.plan(),
                pack: self.model.pack(),
            };
            let buffers = Buffers {
                scratch: &mut self.scratch,
                qscratch: &mut self.qscratch,
            };
            let step = Step {
                observation,
                last_reward,
                action,
            };
            act_one(
                runner,
                (&mut self.window, Some(&mut self.carry)),
                buffers,
                step,
            )
        }
    }

    /// Many episodes served together: one window per slot, one forward pass for every slot
    /// asked in a step (each weight decoded once for all of them). A slot's actions are bit
    /// for bit those an [`OwnedPolicy`] with the same plan gives the same episode.
    #[derive(Debug)]
    pub struct BatchPolicy<'m> {
        model: PackedModel<'m>,
        scratch: Vec<f32>,
        qscratch: Vec<i8>,
        windows: Vec<OwnedWindow>,
        carries: Vec<OwnedCarry>,
    }

    impl<'m> BatchPolicy<'m> {
        /// `plan.batch` slots for `model`, each conditioned on `target_return`.
        pub fn new(model: Model<'m>, plan: Plan, target_return: f32) -> Result<Self, Error> {
            let model = PackedModel::new(model, plan)?;
            let windows = (0..model.plan().batch)
                .map(|_| owned_window(model.model(), target_return))
                .collect::<Result<_, _>>()?;
            Ok(BatchPolicy {
                scratch: vec![0.0; model.scratch_len()],
                qscratch: vec![0; model.qscratch_len()],
                carries: (0..model.plan().batch)
                    .map(|_| owned_carry(model.model()))
                    .collect(),
                model,
                windows,
            })
        }

        /// Number of slots.
        pub fn slots(&self) -> usize {
            self.windows.len()
        }

        /// Starts a new episode in `slot`, conditioned on `target_return` (see
        /// [`super::Policy::reset`]).
        pub fn reset(&mut self, slot: usize, target_return: f32) -> Result<(), Error> {
            self.windows[slot].reset(target_return)?;
            self.carries[slot].clear();
            Ok(())
        }

        /// One step for each slot of `slots` (distinct, each below [`BatchPolicy::slots`]):
        /// slot `slots[i]` sees
        /// `observations[i]` (`state_dim` values) and `rewards[i]`, and its action goes to
        /// `actions[i·act_dim ..]`. Slots whose windows hold the same number of timesteps
        /// share one forward pass (in lockstep evaluation, all of them).
        pub fn act(
            &mut self,
            slots: &[usize],
            observations: &[&[f32]],
            rewards: &[f32],
            actions: &mut [f32],
        ) -> Result<(), Error> {
            let ad = self.model.model().config().act_dim;
            if observations.len() != slots.len() || rewards.len() != slots.len() {
                return Err(Error::BadInput("one observation and one reward per slot"));
            }
            if actions.len() != slots.len() * ad {
                return Err(Error::BadInput(
                    "the action buffer must hold act_dim values per slot",
                ));
            }
            if slots.iter().any(|&s| s >= self.windows.len()) {
                return Err(Error::BadInput("a slot past the batch"));
            }
            for (k, &s) in slots.iter().enumerate() {
                if slots[..k].contains(&s) {
                    return Err(Error::BadInput("a slot asked twice in one step"));
                }
                self.windows[s].push(observations[k], rewards[k])?;
            }
            // One pass per context length (slots that started their episodes at other times).
            let mut lengths: Vec<usize> = slots.iter().map(|&s| self.windows[s].len()).collect();
            lengths.sort_unstable();
            lengths.dedup();
            let mut out = vec![0.0; actions.len()];
            for n in lengths {
                // In slot order, the order of the carries (a batch's order changes no bit).
                let mut group: Vec<usize> = (0..slots.len())
                    .filter(|&k| self.windows[slots[k]].len() == n)
                    .collect();
                group.sort_unstable_by_key(|&k| slots[k]);
                let contexts: Vec<Context<'_>> = group
                    .iter()
                    .map(|&k| self.windows[slots[k]].context())
                    .collect();
                let tokens = self.windows[slots[group[0]]].tokens();
                let asked = |s: usize| group.iter().any(|&k| slots[k] == s);
                let mut carried: Vec<Carried<'_>> = (self.carries.iter_mut())
                    .zip(&self.windows)
                    .enumerate()
                    .filter(|&(s, _)| asked(s))
                    .map(|(_, (carry, window))| carry.align(window.first_token(), tokens))
                    .collect();
                let out = &mut out[..group.len() * ad];
                let pass = Pass {
                    contexts: &contexts,
                    carried: Some(&mut carried),
                };
                let buffers = Buffers {
                    scratch: &mut self.scratch,
                    qscratch: &mut self.qscratch,
                };
                self.model.infer_carried(pass, buffers, out)?;
                for &k in &group {
                    self.carries[slots[k]].filled(tokens);
                }
                for (i, &k) in group.iter().enumerate() {
                    actions[k * ad..(k + 1) * ad].copy_from_slice(&out[i * ad..(i + 1) * ad]);
                }
            }
            for (k, &s) in slots.iter().enumerate() {
                self.windows[s].record(&actions[k * ad..(k + 1) * ad]);
            }
            Ok(())
        }
    }
}

#[cfg(feature = "alloc")]
pub use owned::{BatchPolicy, OwnedPolicy};

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(return_horizon: usize) -> WindowShape {
        WindowShape {
            state_dim: 1,
            act_dim: 1,
            context: 3,
            max_ep_len: 10,
            return_horizon,
            return_scale: 4.0,
        }
    }

    /// Pushes `rewards` (the first is ignored, as on an episode's first step) and returns
    /// the return tokens of the window after each push.
    fn tokens(shape: WindowShape, target: f32, rewards: &[f32]) -> [[f32; 3]; 4] {
        let mut w = Window::new(shape, [0.0f32; 9], [0u32; 3], target).unwrap();
        let mut out = [[0.0; 3]; 4];
        for (i, r) in rewards.iter().enumerate() {
            w.push(&[0.0], *r).unwrap();
            let c = w.context();
            out[i][..c.returns_to_go.len()].copy_from_slice(c.returns_to_go);
        }
        out
    }

    #[test]
    fn the_classic_token_is_the_return_to_go() {
        let t = tokens(shape(0), 30.0, &[0.0, 5.0, 5.0, 2.0]);
        assert_eq!(t[0], [30.0, 0.0, 0.0]);
        assert_eq!(t[2], [30.0, 25.0, 20.0]);
        // The oldest slides out.
        assert_eq!(t[3], [25.0, 20.0, 18.0]);
    }

    #[test]
    fn a_horizon_token_is_the_rate_the_rest_needs_clamped() {
        // 30 over 10 steps: 3 per step; after earning 5 at step 1, 25 over 9 steps.
        let t = tokens(shape(5), 30.0, &[0.0, 5.0, 0.0, 50.0]);
        assert_eq!(t[0][0], 3.0);
        assert_eq!(t[1][1], 25.0 / 9.0);
        assert_eq!(t[2][2], 25.0 / 8.0);
        // Past the target: nothing more to earn, rate 0.
        assert_eq!(t[3][2], 0.0);
        // Far above the data: clamped to the return scale.
        assert_eq!(tokens(shape(5), 1e6, &[0.0, 0.0, 0.0, 0.0])[3], [4.0; 3]);
        // Past the episode's end: one step left, not a division by zero.
        assert_eq!(crate::return_token(6.0, 12, 5, 10, 10.0), 6.0);
    }

    #[test]
    fn a_nan_target_is_refused_and_the_episode_goes_on() {
        let mut w = Window::new(shape(0), [0.0f32; 9], [0u32; 3], 30.0).unwrap();
        w.push(&[1.0], 0.0).unwrap();
        assert_eq!(w.reset(f32::NAN), Err(Error::NonFiniteInput));
        assert_eq!(w.reset(f32::INFINITY), Err(Error::NonFiniteInput));
        // The window still holds its step and its target, and takes the next.
        assert_eq!(w.context().returns_to_go, &[30.0]);
        w.push(&[2.0], 5.0).unwrap();
        assert_eq!(w.context().returns_to_go, &[30.0, 25.0]);
    }
}
