//! Provides `ab --time-budget`: from the measured cost of a frame of every chain at every
//! thread count, the frame counts, repeats, thread counts and sections that fit in the budget,
//! and a line for everything it dropped.

/// What an A/B report will run.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Plan {
    /// Frame counts timed (the largest is each run's length).
    pub frames: Vec<u32>,
    /// Repeats of the interleaved runs.
    pub repeats: u32,
    /// Thread counts.
    pub threads: Vec<usize>,
    /// Whether the equal-rays section runs.
    pub equal_rays: bool,
    /// Whether the sweep runs.
    pub sweep: bool,
}

/// The measured costs the estimate is made of.
#[derive(Debug, Clone)]
pub(super) struct Costs {
    /// Seconds per frame of each chain (in `--chains` order) at each thread count of the plan,
    /// `per_frame[threads index][chain]`.
    pub per_frame: Vec<Vec<f64>>,
    /// Seconds of the reference render (0 when it is cached or not needed).
    pub reference: f64,
    /// Frames of every chain the equal-rays section renders (at the largest thread count).
    pub equal_rays_frames: f64,
    /// Frames of the sweep (sets x the longest run, at the largest thread count).
    pub sweep_frames: f64,
}

/// The estimated seconds of `plan` (its thread counts index into `all_threads`, the ones the
/// costs were measured at).
pub(super) fn estimate(plan: &Plan, all_threads: &[usize], costs: &Costs) -> f64 {
    let last = f64::from(*plan.frames.last().unwrap_or(&0));
    let mut secs = costs.reference;
    let mut widest = 0;
    for t in &plan.threads {
        let i = all_threads.iter().position(|x| x == t).unwrap_or(0);
        widest = if all_threads[i] >= all_threads[widest] {
            i
        } else {
            widest
        };
        secs += f64::from(plan.repeats) * last * costs.per_frame[i].iter().sum::<f64>();
    }
    let per_frame_widest: f64 = costs.per_frame[widest].iter().sum::<f64>();
    let chains = costs.per_frame[widest].len().max(1) as f64;
    if plan.equal_rays {
        secs += costs.equal_rays_frames * per_frame_widest;
    }
    if plan.sweep {
        secs += costs.sweep_frames * per_frame_widest / chains;
    }
    secs
}

/// The largest part of `wanted` that fits in `budget` seconds, and what was dropped, one line
/// each. It gives up, in this order: repeats above three, the longest frame counts (one at a
/// time, keeping one), repeats down to two, thread counts other than the largest, the sweep,
/// the equal-rays section, the last repeat, and then halves the frame count until it fits.
pub(super) fn fit(wanted: &Plan, costs: &Costs, budget: f64) -> (Plan, Vec<String>) {
    let all_threads = wanted.threads.clone();
    let mut plan = wanted.clone();
    let mut dropped = Vec::new();
    let fits = |p: &Plan| estimate(p, &all_threads, costs) <= budget;
    while !fits(&plan) && plan.repeats > 3 {
        plan.repeats -= 1;
    }
    if plan.repeats < wanted.repeats {
        dropped.push(format!("repeats {} -> {}", wanted.repeats, plan.repeats));
    }
    while !fits(&plan) && plan.frames.len() > 1 {
        let f = plan.frames.pop().unwrap_or(0);
        dropped.push(format!("frame count {f}"));
    }
    let before = plan.repeats;
    while !fits(&plan) && plan.repeats > 2 {
        plan.repeats -= 1;
    }
    if plan.repeats < before {
        dropped.push(format!("repeats {before} -> {}", plan.repeats));
    }
    if !fits(&plan) && plan.threads.len() > 1 {
        let widest = *plan.threads.iter().max().unwrap_or(&1);
        for t in plan.threads.iter().filter(|&&t| t != widest) {
            dropped.push(format!("{t} thread(s)"));
        }
        plan.threads = vec![widest];
    }
    if !fits(&plan) && plan.sweep {
        plan.sweep = false;
        dropped.push("section sweep".to_string());
    }
    if !fits(&plan) && plan.equal_rays {
        plan.equal_rays = false;
        dropped.push("section equal-rays".to_string());
    }
    if !fits(&plan) && plan.repeats > 1 {
        dropped.push(format!("repeats {} -> 1", plan.repeats));
        plan.repeats = 1;
    }
    let longest = *plan.frames.last().unwrap_or(&1);
    while !fits(&plan) && plan.frames[0] > 1 {
        plan.frames[0] = (plan.frames[0] / 2).max(1);
    }
    if plan.frames[0] < longest && plan.frames.len() == 1 {
        dropped.push(format!("frames {longest} -> {}", plan.frames[0]));
    }
    (plan, dropped)
}

/// Parses a duration: `90`, `90s`, `10m`, `1.5h`.
pub(super) fn parse_duration(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let (number, scale) = match t.chars().last() {
        Some('s') => (&t[..t.len() - 1], 1.0),
        Some('m') => (&t[..t.len() - 1], 60.0),
        Some('h') => (&t[..t.len() - 1], 3600.0),
        _ => (t, 1.0),
    };
    match number.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v * scale),
        _ => Err(format!(
            "`{text}` is no duration (give seconds, or e.g. 90s, 10m, 1.5h)"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wanted() -> Plan {
        Plan {
            frames: vec![100, 300, 1000],
            repeats: 5,
            threads: vec![1, 2],
            equal_rays: true,
            sweep: true,
        }
    }

    /// 10 ms a frame per chain at one thread, 5 ms at two; two chains.
    fn costs() -> Costs {
        Costs {
            per_frame: vec![vec![0.01, 0.01], vec![0.005, 0.005]],
            reference: 5.0,
            equal_rays_frames: 200.0,
            sweep_frames: 3000.0,
        }
    }

    #[test]
    fn the_estimate_adds_every_run() {
        // 5 repeats x 1000 frames x (0.02 + 0.01) + 5 + 200 x 0.01 + 3000 x 0.01 / 2.
        let e = estimate(&wanted(), &[1, 2], &costs());
        assert!((e - (150.0 + 5.0 + 2.0 + 15.0)).abs() < 1e-9, "{e}");
    }

    #[test]
    fn a_plan_that_fits_is_kept_whole() {
        let (plan, dropped) = fit(&wanted(), &costs(), 1000.0);
        assert_eq!(plan, wanted());
        assert!(dropped.is_empty());
    }

    #[test]
    fn a_tight_budget_drops_repeats_then_the_longest_runs_and_says_so() {
        // 3 repeats of 1000 frames cost 90 s + 22 s; of 300 frames 27 s + 22 s.
        let (plan, dropped) = fit(&wanted(), &costs(), 60.0);
        assert_eq!(plan.frames, [100, 300]);
        assert_eq!(plan.repeats, 3);
        assert_eq!(plan.threads, [1, 2]);
        assert_eq!(dropped, ["repeats 5 -> 3", "frame count 1000"]);
        assert!(estimate(&plan, &[1, 2], &costs()) <= 60.0);
    }

    #[test]
    fn a_tiny_budget_keeps_one_short_run() {
        let (plan, dropped) = fit(&wanted(), &costs(), 5.5);
        assert_eq!(plan.repeats, 1);
        assert_eq!(plan.threads, [2]);
        assert!(!plan.sweep && !plan.equal_rays);
        assert!(plan.frames.len() == 1 && plan.frames[0] < 100, "{plan:?}");
        assert!(dropped.iter().any(|d| d == "1 thread(s)"), "{dropped:?}");
    }

    #[test]
    fn durations_take_units() {
        assert_eq!(parse_duration("90"), Ok(90.0));
        assert_eq!(parse_duration("10m"), Ok(600.0));
        assert_eq!(parse_duration("1.5h"), Ok(5400.0));
        assert!(parse_duration("soon")
            .unwrap_err()
            .contains("`soon` is no duration"));
        assert!(parse_duration("-3m").is_err());
    }
}
