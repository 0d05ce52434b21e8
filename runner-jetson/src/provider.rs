//! Execution providers: which ones were asked for, which registered, and which ran the net.
//!
//! ONNX Runtime falls back to its CPU provider without a word when TensorRT or CUDA is missing,
//! so every [`crate::OrtBackend`] keeps a [`ProviderReport`]: what registered (each provider is
//! registered on its own, so a failure is seen and kept with ONNX Runtime's message) and, from a
//! profiled warm-up run, how many graph nodes each provider actually ran.

use core::fmt;
use core::str::FromStr;

/// An ONNX Runtime execution provider that sccn-jetson can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ExecutionProviderKind {
    /// NVIDIA TensorRT (`TensorrtExecutionProvider`): needs the GPU build of ONNX Runtime with
    /// `libonnxruntime_providers_tensorrt.so` and TensorRT's libraries.
    TensorRt,
    /// NVIDIA CUDA (`CUDAExecutionProvider`): needs the GPU build of ONNX Runtime, CUDA and cuDNN.
    Cuda,
    /// ONNX Runtime's own CPU kernels (`CPUExecutionProvider`), always present.
    Cpu,
}

impl ExecutionProviderKind {
    /// Every provider, in sccn-jetson's default priority order (TensorRT, CUDA, CPU).
    pub const DEFAULT_ORDER: [ExecutionProviderKind; 3] = [Self::TensorRt, Self::Cuda, Self::Cpu];

    /// The short name used on the command line and in JSON output: `tensorrt`, `cuda`, `cpu`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::TensorRt => "tensorrt",
            Self::Cuda => "cuda",
            Self::Cpu => "cpu",
        }
    }

    /// The name ONNX Runtime gives this provider (in profiles and in `GetAvailableProviders`).
    pub const fn ort_name(self) -> &'static str {
        match self {
            Self::TensorRt => "TensorrtExecutionProvider",
            Self::Cuda => "CUDAExecutionProvider",
            Self::Cpu => "CPUExecutionProvider",
        }
    }

    /// The provider with ONNX Runtime's name `name`, if it is one of ours.
    pub fn from_ort_name(name: &str) -> Option<Self> {
        Self::DEFAULT_ORDER
            .into_iter()
            .find(|p| p.ort_name() == name)
    }
}

impl fmt::Display for ExecutionProviderKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A provider name that is not `tensorrt`, `trt`, `cuda` or `cpu`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseProviderError {
    /// The text that was given.
    pub given: String,
}

impl fmt::Display for ParseProviderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown execution provider `{}` (expected tensorrt, cuda or cpu)",
            self.given
        )
    }
}

impl core::error::Error for ParseProviderError {}

impl FromStr for ExecutionProviderKind {
    type Err = ParseProviderError;

    /// Parses `tensorrt` (or `trt`), `cuda`, `cpu`, any case, or ONNX Runtime's own names.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let lower = s.trim().to_ascii_lowercase();
        match lower.as_str() {
            "tensorrt" | "trt" => Ok(Self::TensorRt),
            "cuda" => Ok(Self::Cuda),
            "cpu" => Ok(Self::Cpu),
            _ => Self::from_ort_name(s.trim()).ok_or_else(|| ParseProviderError {
                given: s.to_string(),
            }),
        }
    }
}

/// A provider that could not be registered, with ONNX Runtime's reason.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProviderFailure {
    /// The provider.
    pub provider: ExecutionProviderKind,
    /// ONNX Runtime's message, e.g. "TensorRT execution provider is not enabled in this build."
    pub reason: String,
}

/// How many graph nodes one provider ran in the profiled warm-up run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodePlacement {
    /// ONNX Runtime's provider name (`TensorrtExecutionProvider`, `CPUExecutionProvider`, ...);
    /// kept as text because ONNX Runtime may place nodes on providers sccn does not name.
    pub provider: String,
    /// Number of distinct nodes (after ONNX Runtime's graph fusion; a TensorRT engine counts as one).
    pub nodes: usize,
}

/// Which providers were asked for, which registered and which ran the net.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProviderReport {
    /// Providers asked for, in priority order.
    pub requested: Vec<ExecutionProviderKind>,
    /// Providers whose registration succeeded, in priority order.
    pub registered: Vec<ExecutionProviderKind>,
    /// Providers that failed to register.
    pub unavailable: Vec<ProviderFailure>,
    /// Nodes per provider in the profiled warm-up run, sorted by provider name; `None` when no
    /// profiled run was made (profiling off or no warm-up run).
    pub placement: Option<Vec<NodePlacement>>,
}

impl ProviderReport {
    /// Nodes that `provider` ran in the profiled warm-up run (`None` without a profile).
    pub fn nodes_on(&self, provider: ExecutionProviderKind) -> Option<usize> {
        self.placement.as_ref().map(|placement| {
            placement
                .iter()
                .filter(|p| p.provider == provider.ort_name())
                .map(|p| p.nodes)
                .sum()
        })
    }

    /// The provider that runs the net: the highest-priority requested provider that ran at least
    /// one node of the profiled warm-up run; without a profile, the first registered provider;
    /// CPU when nothing registered (ONNX Runtime's own fallback).
    pub fn active(&self) -> ExecutionProviderKind {
        if self.placement.is_some() {
            let ran = |p: &ExecutionProviderKind| self.nodes_on(*p).unwrap_or(0) > 0;
            if let Some(p) = self.requested.iter().find(|p| ran(p)) {
                return *p;
            }
            if let Some(p) = ExecutionProviderKind::DEFAULT_ORDER.iter().find(|p| ran(p)) {
                return *p;
            }
        }
        self.registered
            .first()
            .copied()
            .unwrap_or(ExecutionProviderKind::Cpu)
    }

    /// True when the net does not run on the first requested provider (a fallback happened).
    pub fn fell_back(&self) -> bool {
        self.requested
            .first()
            .is_some_and(|first| *first != self.active())
    }

    /// True when the profile shows nodes on some provider other than [`Self::active`] (e.g. a
    /// TensorRT engine with a few CPU nodes around it).
    pub fn is_mixed(&self) -> bool {
        let active = self.active().ort_name();
        self.placement.as_ref().is_some_and(|placement| {
            placement
                .iter()
                .any(|p| p.provider != active && p.nodes > 0)
        })
    }

    /// One line for people: `tensorrt`, or `cpu (fallback; tensorrt unavailable: ...)`.
    pub fn summary(&self) -> String {
        let mut line = self.active().name().to_string();
        let mut notes: Vec<String> = Vec::new();
        if self.fell_back() {
            notes.push("fallback".to_string());
        }
        for failure in &self.unavailable {
            notes.push(format!(
                "{} unavailable: {}",
                failure.provider,
                failure.reason.trim()
            ));
        }
        if self.is_mixed()
            && let Some(placement) = &self.placement
        {
            let parts: Vec<String> = placement
                .iter()
                .map(|p| format!("{} {}", p.provider, p.nodes))
                .collect();
            notes.push(format!("nodes: {}", parts.join(", ")));
        }
        if !notes.is_empty() {
            line.push_str(" (");
            line.push_str(&notes.join("; "));
            line.push(')');
        }
        line
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn report(placement: Option<Vec<(&str, usize)>>) -> ProviderReport {
        ProviderReport {
            requested: ExecutionProviderKind::DEFAULT_ORDER.to_vec(),
            registered: vec![ExecutionProviderKind::Cpu],
            unavailable: vec![
                ProviderFailure {
                    provider: ExecutionProviderKind::TensorRt,
                    reason: "not enabled in this build".into(),
                },
                ProviderFailure {
                    provider: ExecutionProviderKind::Cuda,
                    reason: "not enabled".into(),
                },
            ],
            placement: placement.map(|v| {
                v.into_iter()
                    .map(|(provider, nodes)| NodePlacement {
                        provider: provider.into(),
                        nodes,
                    })
                    .collect()
            }),
        }
    }

    #[test]
    fn names_round_trip() {
        for p in ExecutionProviderKind::DEFAULT_ORDER {
            assert_eq!(p.name().parse::<ExecutionProviderKind>(), Ok(p));
            assert_eq!(p.ort_name().parse::<ExecutionProviderKind>(), Ok(p));
            assert_eq!(ExecutionProviderKind::from_ort_name(p.ort_name()), Some(p));
        }
        assert_eq!("TRT".parse(), Ok(ExecutionProviderKind::TensorRt));
        let err = "gpu".parse::<ExecutionProviderKind>().unwrap_err();
        assert!(err.to_string().contains("`gpu`"));
    }

    #[test]
    fn cpu_fallback_is_reported() {
        let r = report(Some(vec![("CPUExecutionProvider", 9)]));
        assert_eq!(r.active(), ExecutionProviderKind::Cpu);
        assert!(r.fell_back());
        assert!(!r.is_mixed());
        let s = r.summary();
        assert!(s.starts_with("cpu (fallback; tensorrt unavailable"), "{s}");
        assert!(s.contains("cuda unavailable"), "{s}");
    }

    #[test]
    fn tensorrt_with_cpu_nodes_is_active_and_mixed() {
        let mut r = report(Some(vec![
            ("CPUExecutionProvider", 3),
            ("TensorrtExecutionProvider", 1),
        ]));
        r.registered = ExecutionProviderKind::DEFAULT_ORDER.to_vec();
        r.unavailable.clear();
        assert_eq!(r.active(), ExecutionProviderKind::TensorRt);
        assert!(!r.fell_back());
        assert!(r.is_mixed());
        assert_eq!(r.nodes_on(ExecutionProviderKind::Cpu), Some(3));
        assert!(r.summary().starts_with("tensorrt (nodes: "));
    }

    #[test]
    fn registered_provider_that_ran_nothing_is_not_active() {
        // TensorRT registered, but the profile shows every node on CPU.
        let mut r = report(Some(vec![("CPUExecutionProvider", 5)]));
        r.registered = vec![ExecutionProviderKind::TensorRt, ExecutionProviderKind::Cpu];
        assert_eq!(r.active(), ExecutionProviderKind::Cpu);
        // Without a profile the first registered provider is all we know.
        r.placement = None;
        assert_eq!(r.active(), ExecutionProviderKind::TensorRt);
        assert_eq!(r.nodes_on(ExecutionProviderKind::Cpu), None);
    }
}
