//! The dense layer every network here is made of.
//!
//! Same parameters and names as `candle_nn::Linear` (`weight` `(out, in)`, `bias` `(out)`),
//! but while gradients are tracked the bias is added through a rank-1 matrix product instead
//! of a broadcast: candle's backward of a broadcast over many rows is a strided reduction,
//! which dominated training time on `T x F`-row inputs; the product's backward is a matrix
//! product. At inference (nothing tracked) the plain broadcast add is a single pass.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

/// `y = x W^T + b` over the last dimension of `x`.
#[derive(Debug, Clone)]
pub struct Dense {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl Dense {
    /// Weights with candle's default initialisation (re-seeded by
    /// [`seed_variables`](crate::model::seed_variables) for training).
    pub fn new(input: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        let bound = 1.0 / (input as f64).sqrt();
        let weight = vb.get_with_hints(
            (output, input),
            "weight",
            candle_nn::init::DEFAULT_KAIMING_NORMAL,
        )?;
        let bias = vb.get_with_hints(
            output,
            "bias",
            Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?;
        Ok(Self {
            weight,
            bias: Some(bias),
        })
    }

    /// Without a bias.
    pub fn no_bias(input: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints(
                (output, input),
                "weight",
                candle_nn::init::DEFAULT_KAIMING_NORMAL,
            )?,
            bias: None,
        })
    }

    /// Weights and bias starting at zero (so a network's output starts at zero).
    pub fn zeros(input: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints((output, input), "weight", Init::Const(0.0))?,
            bias: Some(vb.get_with_hints(output, "bias", Init::Const(0.0))?),
        })
    }
}

impl Dense {
    /// The weight `(out, in)`.
    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// The bias `(out)`, if any.
    pub fn bias(&self) -> Option<&Tensor> {
        self.bias.as_ref()
    }
}

impl Module for Dense {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let dims = x.dims().to_vec();
        let input = *dims.last().unwrap_or(&0);
        let rows = x.elem_count() / input.max(1);
        let flat = x.reshape((rows, input))?;
        let mut y = flat.matmul(&self.weight.t()?)?;
        if let Some(b) = &self.bias {
            y = if self.weight.track_op() || b.track_op() || x.track_op() {
                // Training: a rank-1 product, whose backward is fast (see the module docs).
                let ones = Tensor::ones((rows, 1), x.dtype(), x.device())?;
                (y + ones.matmul(&b.unsqueeze(0)?)?)?
            } else {
                y.broadcast_add(b)?
            };
        }
        let mut out = dims;
        if let Some(last) = out.last_mut() {
            *last = self.weight.dim(0)?;
        }
        y.reshape(out)
    }
}
