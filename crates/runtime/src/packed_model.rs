//! A model packed once for its plan's kernel ([`PackedModel`]): what a host policy runs.

use crate::forward::{Buffers, Context, Pass};
use crate::model::Model;
use crate::packed::Pack;
use crate::plan::Plan;
use crate::Error;

/// A model with its weights laid out once for one plan's kernel: on a host (AVX2 or
/// AVX-512), no weight is decoded or transposed per action. Its actions are bit for bit those of
/// [`Model::infer_batch`] with the same plan; on kernels without panels it is that.
#[derive(Debug)]
pub struct PackedModel<'m> {
    model: Model<'m>,
    plan: Plan,
    pack: Pack,
}

impl<'m> PackedModel<'m> {
    /// Packs `model` for `plan` (its batch size is the most contexts a pass may serve).
    pub fn new(model: Model<'m>, plan: Plan) -> Result<PackedModel<'m>, Error> {
        let plan = plan.with_batch(plan.batch.max(1));
        Ok(PackedModel {
            pack: Pack::new(&model, &plan)?,
            model,
            plan,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model<'m> {
        &self.model
    }

    /// The plan it was packed for.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Its packed weights, for the forward pass.
    pub(crate) fn pack(&self) -> crate::forward::PackRef<'_> {
        Some(&self.pack)
    }

    /// Bytes of packed weights it holds (0 on a kernel without panels).
    pub fn packed_bytes(&self) -> usize {
        self.pack.bytes()
    }

    /// f32 values of scratch a pass needs ([`Model::scratch_len_for`] of the plan).
    pub fn scratch_len(&self) -> usize {
        self.model.scratch_len_for(&self.plan)
    }

    /// i8 values of the second scratch a pass needs ([`Model::qscratch_len_for`]).
    pub fn qscratch_len(&self) -> usize {
        self.model.qscratch_len_for(&self.plan)
    }

    /// [`PackedModel::infer_batch`] with block 0's projections of each context's
    /// leading tokens carried from earlier passes (one [`Carried`] per context; the
    /// pass fills the rest of each).
    pub(crate) fn infer_carried(
        &self,
        pass: Pass<'_, '_>,
        buffers: Buffers<'_>,
        actions: &mut [f32],
    ) -> Result<(), Error> {
        self.model
            .run(&self.plan, self.pack(), pass, buffers, actions)
    }

    /// [`Model::infer_batch`] with this model's plan and its packed weights.
    pub fn infer_batch(
        &self,
        contexts: &[Context<'_>],
        scratch: &mut [f32],
        qscratch: &mut [i8],
        actions: &mut [f32],
    ) -> Result<(), Error> {
        let buffers = Buffers { scratch, qscratch };
        self.model.run(
            &self.plan,
            self.pack(),
            Pass::of(contexts),
            buffers,
            actions,
        )
    }
}
