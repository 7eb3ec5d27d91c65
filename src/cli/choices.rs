//! Human-readable lines about what training chose (printed by `train` and `model info`).

use rigsynth::model::Model;

/// The lines: default method, validated settings with their scores, the regression's choice,
/// the expected error of the default method's worst expressions.
pub fn choice_lines(model: &Model) -> Vec<String> {
    let mut out = Vec::new();
    let info = &model.info;
    match &info.validation {
        Some(v) => {
            out.push(format!(
                "default method: {} (held-out validation over {} identities × {} expressions: {})",
                v.method,
                v.identities.len(),
                v.expressions.len(),
                v.expressions.join(", ")
            ));
            let t = &v.tuned;
            let f = |x: Option<f64>| x.map_or("default".to_string(), |x| format!("{x}"));
            out.push(format!(
                "global-local settings: global prior {}, identity prior {}, motion fade {} mm, coarse weight {}, λ_O {}, λ_C {}; global [VT02] prior {}",
                f(t.global_prior),
                f(t.identity_prior),
                f(t.motion_fade_mm),
                f(t.coarse_weight),
                f(t.lambda_overlap),
                f(t.lambda_consistency),
                f(t.vt02_prior)
            ));
            out.push("validation candidates (score = position/position_copy + normal/normal_copy, lower is better):".into());
            for c in &v.candidates {
                let s = &c.settings;
                let desc = if c.method == "global-local" {
                    format!(
                        " [gp {} ip {} fade {} cw {} λO {} λC {}]",
                        f(s.global_prior),
                        f(s.identity_prior),
                        f(s.motion_fade_mm),
                        f(s.coarse_weight),
                        f(s.lambda_overlap),
                        f(s.lambda_consistency)
                    )
                } else if c.method == "global" {
                    format!(" [prior {}]", f(s.vt02_prior))
                } else {
                    String::new()
                };
                out.push(format!(
                    "  {:<17} {:.4} mm {:.3}° score {:.3}{}",
                    c.method, c.position_error_mm, c.normal_error_deg, c.score, desc
                ));
            }
        }
        None => out.push(format!(
            "default method: {} (no validation at training)",
            rigsynth::synth::Method::default_for(model).name()
        )),
    }
    if let Some(r) = &info.regression {
        out.push(format!(
            "local-regression: {} regions × {} layouts, ridge {} (exact leave-one-out over {} candidates, {:.1} s)",
            r.regions,
            r.layouts,
            r.ridge,
            r.candidates.len(),
            r.seconds
        ));
    }
    let expected = rigsynth::synth::quality::expected_errors(model, rigsynth::synth::Method::default_for(model));
    if !expected.is_empty() {
        let mut worst: Vec<(&String, &rigsynth::model::expected::ExpectedError)> = expected.iter().collect();
        worst.sort_by(|a, b| b.1.position_mean_mm.total_cmp(&a.1.position_mean_mm));
        let list: Vec<String> = worst
            .iter()
            .take(5)
            .map(|(n, e)| {
                format!(
                    "{n} {:.3} mm (p95 {:.3}) {:.2}°",
                    e.position_mean_mm, e.position_p95_mm, e.normal_mean_deg
                )
            })
            .collect();
        out.push(format!("expected error, worst expressions: {}", list.join("; ")));
    }
    out
}
