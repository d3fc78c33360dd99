//! The probe's decoder (PROTOCOL.md section 4, "Prediction error"): feature
//! standardisation, PCA and ridge regression in closed form, on libtorch in
//! f64, with the semantics of scikit-learn's
//! `make_pipeline(StandardScaler(), PCA(n_components=min(C, rows, cols),
//! svd_solver="full"), Ridge(alpha))`:
//!
//! - **StandardScaler**: per-column mean and population std (`ddof = 0`) of
//!   the fitting rows; a column scikit-learn calls constant (variance at most
//!   `n eps var + (n mean eps)^2`) is divided by 1 instead.
//! - **PCA**: the standardised rows are centred again and decomposed by an
//!   exact thin SVD; the first `min(C, rows, cols)` right singular vectors are
//!   the components, and a row's scores are its centred features times them.
//!   (scikit-learn's default `svd_solver="auto"` would pick a randomized,
//!   approximate solver at the probe's sizes; the exact one is what it
//!   approximates.) The signs of the components are arbitrary and cancel in
//!   the predictions.
//! - **Ridge** with an intercept: scores and targets are centred, the
//!   weights solve `(T'T + alpha I) w = T'y`, and the intercept is
//!   `mean(y) - mean(T) w`.
//!
//! Checked against scikit-learn in `tests/probe.rs`.

use tch::{Device, Kind, Tensor};

/// A fitted standardise -> PCA -> ridge decoder from feature rows to targets.
#[derive(Debug)]
pub struct RidgeDecoder {
    feature_mean: Tensor,
    feature_scale: Tensor,
    pca_mean: Tensor,
    /// `[F, C]`: the components as columns.
    components: Tensor,
    /// `[C, T]`.
    coef: Tensor,
    /// `[T]`.
    intercept: Tensor,
}

impl RidgeDecoder {
    /// Fits the decoder on rows `x` `[R, F]` with targets `y` `[R, T]`
    /// (converted to f64 on `x`'s device), keeping at most `max_components`
    /// principal components, with ridge penalty `alpha`.
    ///
    /// # Panics
    /// If the shapes disagree or there are no rows.
    pub fn fit(x: &Tensor, y: &Tensor, max_components: usize, alpha: f64) -> RidgeDecoder {
        let (x, y) = (
            x.to_kind(Kind::Double),
            y.to_kind(Kind::Double).to_device(x.device()),
        );
        let (rows, cols) = (x.size()[0], x.size()[1]);
        assert!(
            rows > 0 && y.size()[0] == rows,
            "decoder rows: x {:?}, y {:?}",
            x.size(),
            y.size()
        );
        let feature_mean = x.mean_dim(0, false, Kind::Double);
        let var = (&x - &feature_mean)
            .square()
            .mean_dim(0, false, Kind::Double);
        let n = rows as f64;
        let eps = f64::EPSILON;
        let constant = var.le_tensor(&(n * eps * &var + (n * eps * &feature_mean).square()));
        let feature_scale = var.sqrt().masked_fill(&constant, 1.0);
        let standardised = (&x - &feature_mean) / &feature_scale;

        let pca_mean = standardised.mean_dim(0, false, Kind::Double);
        let centred = &standardised - &pca_mean;
        let keep = (max_components as i64).min(rows).min(cols);
        let (_u, _s, v) = centred.svd(true, true);
        let components = v.narrow(1, 0, keep);

        let scores = centred.matmul(&components);
        let score_mean = scores.mean_dim(0, false, Kind::Double);
        let target_mean = y.mean_dim(0, false, Kind::Double);
        let (sc, yc) = (&scores - &score_mean, &y - &target_mean);
        let eye = Tensor::eye(keep, (Kind::Double, x.device()));
        let gram = sc.transpose(0, 1).matmul(&sc) + alpha * eye;
        let coef = Tensor::linalg_solve(&gram, &sc.transpose(0, 1).matmul(&yc), true);
        let intercept = target_mean - score_mean.matmul(&coef);
        RidgeDecoder {
            feature_mean,
            feature_scale,
            pca_mean,
            components,
            coef,
            intercept,
        }
    }

    /// Decodes rows `x` `[R, F]` (any float kind and device) into `[R, T]` f64
    /// on the CPU.
    pub fn predict(&self, x: &Tensor) -> Tensor {
        let x = x
            .to_kind(Kind::Double)
            .to_device(self.feature_mean.device());
        let standardised = (x - &self.feature_mean) / &self.feature_scale;
        let scores = (standardised - &self.pca_mean).matmul(&self.components);
        (scores.matmul(&self.coef) + &self.intercept).to_device(Device::Cpu)
    }

    /// The number of principal components kept.
    pub fn components(&self) -> usize {
        self.components.size()[1] as usize
    }
}
