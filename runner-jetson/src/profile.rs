//! Reads ONNX Runtime's profile (Chrome trace JSON) to learn which provider ran each node.
//!
//! Each executed node gives an event `{"cat": "Node", "name": "<node>_kernel_time",
//! "args": {"provider": "CPUExecutionProvider", ...}}`; a TensorRT engine shows up as one fused
//! node on `TensorrtExecutionProvider`. This is the only placement record ONNX Runtime's C API
//! gives without a debug build, so the backend profiles its warm-up run and reads it here.

use std::collections::{BTreeMap, BTreeSet};

use crate::provider::NodePlacement;

/// Nodes per provider in an ONNX Runtime profile, sorted by provider name.
///
/// Errors with a short message when the text is not a JSON array of trace events.
pub fn node_placement(profile_json: &str) -> Result<Vec<NodePlacement>, String> {
    let events: serde_json::Value =
        serde_json::from_str(profile_json).map_err(|e| format!("profile is not JSON: {e}"))?;
    let events = events
        .as_array()
        .ok_or_else(|| "profile is not a JSON array of events".to_string())?;
    let mut nodes: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for event in events {
        if event.get("cat").and_then(|c| c.as_str()) != Some("Node") {
            continue;
        }
        let Some(name) = event.get("name").and_then(|n| n.as_str()) else {
            continue;
        };
        // Fence events carry no provider; only the kernel event says where the node ran.
        let Some(node) = name.strip_suffix("_kernel_time") else {
            continue;
        };
        let Some(provider) = event
            .get("args")
            .and_then(|a| a.get("provider"))
            .and_then(|p| p.as_str())
        else {
            continue;
        };
        nodes
            .entry(provider.to_string())
            .or_default()
            .insert(node.to_string());
    }
    Ok(nodes
        .into_iter()
        .map(|(provider, names)| NodePlacement {
            provider,
            nodes: names.len(),
        })
        .collect())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn counts_distinct_nodes_per_provider() {
        let json = r#"[
            {"cat": "Session", "name": "session_initialization", "args": {}},
            {"cat": "Node", "name": "conv_fence_before", "args": {"op_name": "Conv"}},
            {"cat": "Node", "name": "conv_kernel_time", "args": {"provider": "CPUExecutionProvider"}},
            {"cat": "Node", "name": "conv_kernel_time", "args": {"provider": "CPUExecutionProvider"}},
            {"cat": "Node", "name": "relu_kernel_time", "args": {"provider": "CPUExecutionProvider"}},
            {"cat": "Node", "name": "TRTKernel_graph_0_kernel_time",
             "args": {"provider": "TensorrtExecutionProvider"}}
        ]"#;
        let placement = node_placement(json).unwrap();
        assert_eq!(
            placement,
            vec![
                NodePlacement {
                    provider: "CPUExecutionProvider".into(),
                    nodes: 2
                },
                NodePlacement {
                    provider: "TensorrtExecutionProvider".into(),
                    nodes: 1
                },
            ]
        );
    }

    #[test]
    fn bad_profiles_are_errors() {
        assert!(node_placement("not json").is_err());
        assert!(node_placement("{}").is_err());
        assert_eq!(node_placement("[]").unwrap(), vec![]);
    }
}
