//! The JSON schemas of the recording's channels (JSON Schema, as Foxglove
//! reads them): name and schema text per topic.

use super::Topic;

/// `(schema name, JSON schema)` of a topic's messages.
pub fn schema(topic: Topic) -> (&'static str, &'static str) {
    match topic {
        Topic::Frames => (super::image::SCHEMA_NAME, super::image::SCHEMA),
        Topic::Config => (
            "swarmrig.Config",
            r#"{"type":"object","properties":{"path":{"type":"string"},"toml":{"type":"string"}},"required":["path","toml"]}"#,
        ),
        Topic::Detections => (
            "swarmrig.Detections",
            r#"{"type":"object","properties":{"t":{"type":"number"},"detections":{"type":"array","items":{"type":"object","properties":{"id":{"type":"integer"},"decision_margin":{"type":"number"},"corners":{"type":"array","items":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"minItems":4,"maxItems":4}},"required":["id","decision_margin","corners"]}}},"required":["t","detections"]}"#,
        ),
        Topic::Tracks => (
            "swarmrig.Tracks",
            r#"{"type":"object","properties":{"t":{"type":"number"},"tracks":{"type":"array","items":{"type":"object","properties":{"robot":{"type":"string"},"x":{"type":["number","null"]},"y":{"type":["number","null"]},"theta":{"type":["number","null"]},"seen":{"type":"boolean"},"lost":{"type":"boolean"},"vx":{"type":"number"},"vy":{"type":"number"}},"required":["robot","seen","lost","vx","vy"]}}},"required":["t","tracks"]}"#,
        ),
        Topic::Commands => (
            "swarmrig.Commands",
            r#"{"type":"object","properties":{"t":{"type":"number"},"commands":{"type":"array","items":{"type":"object","properties":{"robot":{"type":"string"},"kind":{"enum":["drive","stop"]},"left":{"type":"integer"},"right":{"type":"integer"},"v":{"type":"number"},"w":{"type":"number"},"reason":{"type":["string","null"]}},"required":["robot","kind","left","right","v","w"]}}},"required":["t","commands"]}"#,
        ),
        Topic::Safety => (
            "swarmrig.Safety",
            r#"{"type":"object","properties":{"t":{"type":"number"},"robot":{"type":"string"},"state":{"type":"string"}},"required":["t","robot","state"]}"#,
        ),
        Topic::Links => (
            "swarmrig.LinkStatus",
            r#"{"type":"object","properties":{"t":{"type":"number"},"robot":{"type":"string"},"target":{"type":"string"},"connected":{"type":"boolean"},"connects":{"type":"integer"},"connect_failures":{"type":"integer"},"written":{"type":"integer"},"acked":{"type":"integer"},"timeouts":{"type":"integer"},"io_errors":{"type":"integer"},"malformed":{"type":"integer"},"stale_replaced":{"type":"integer"},"battery":{"type":["integer","null"]},"last_error":{"type":["string","null"]}},"required":["t","robot","connected"]}"#,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_json_naming_its_required_fields() {
        for topic in Topic::ALL {
            let (_, text) = schema(topic);
            let v: serde_json::Value = serde_json::from_str(text).expect("valid JSON");
            let props = v["properties"].as_object().expect("properties");
            for req in v["required"].as_array().expect("required") {
                assert!(props.contains_key(req.as_str().expect("name")), "{topic:?}: {req}");
            }
        }
    }
}
