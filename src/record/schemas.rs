//! The JSON schemas of the recording's own channels, derived from the
//! message structs (`msgs.rs`) with `schemars`: draft-07, every
//! definition inlined (Foxglove resolves no `$ref`s).

use schemars::generate::SchemaSettings;
use schemars::JsonSchema;

use super::msgs::{CommandsMsg, ConfigMsg, DetectionsMsg, LinkMsg, SafetyMsg, TracksMsg};
use super::Topic;

fn derived<T: JsonSchema>() -> Vec<u8> {
    let generator = SchemaSettings::draft07()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    serde_json::to_vec(&generator.into_root_schema_for::<T>()).expect("a schema serialises")
}

/// `(schema name, JSON schema)` of one of the project's own topics.
pub fn schema(topic: Topic) -> (&'static str, Vec<u8>) {
    match topic {
        Topic::Config => ("swarmrig.Config", derived::<ConfigMsg>()),
        Topic::Detections => ("swarmrig.Detections", derived::<DetectionsMsg>()),
        Topic::Tracks => ("swarmrig.Tracks", derived::<TracksMsg>()),
        Topic::Commands => ("swarmrig.Commands", derived::<CommandsMsg>()),
        Topic::Safety => ("swarmrig.Safety", derived::<SafetyMsg>()),
        Topic::Links => ("swarmrig.LinkStatus", derived::<LinkMsg>()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::msgs::{CommandKind, CommandMsg, TrackMsg};

    fn validator(topic: Topic) -> jsonschema::Validator {
        let (_, text) = schema(topic);
        let v: serde_json::Value = serde_json::from_slice(&text).expect("valid JSON");
        jsonschema::draft7::new(&v).expect("a valid draft-07 schema")
    }

    #[test]
    fn every_schema_is_draft_07_with_its_required_fields_declared() {
        for topic in Topic::ALL {
            let (_, text) = schema(topic);
            let v: serde_json::Value = serde_json::from_slice(&text).expect("valid JSON");
            assert!(!text.windows(4).any(|w| w == b"$ref"), "{topic:?}: no references");
            let props = v["properties"].as_object().expect("properties");
            for req in v["required"].as_array().expect("required") {
                assert!(props.contains_key(req.as_str().expect("name")), "{topic:?}: {req}");
            }
            validator(topic);
        }
    }

    /// The schemas say what is written, and refuse what is not.
    #[test]
    fn the_schemas_accept_the_messages_and_refuse_others() {
        let tracks = TracksMsg {
            t: 0.5,
            tracks: vec![TrackMsg {
                robot: "a".into(),
                x: None,
                y: Some(1.0),
                theta: Some(0.0),
                seen: false,
                lost: true,
                vx: 0.0,
                vy: 0.0,
            }],
        };
        let v = validator(Topic::Tracks);
        assert!(v.is_valid(&serde_json::to_value(&tracks).unwrap()));
        assert!(!v.is_valid(&serde_json::json!({"t": "soon", "tracks": []})));
        let commands = CommandsMsg {
            t: 0.0,
            commands: vec![CommandMsg {
                robot: "a".into(),
                kind: CommandKind::Stop,
                left: 0,
                right: 0,
                v: 0.0,
                w: 0.0,
                reason: Some("lost"),
            }],
        };
        let v = validator(Topic::Commands);
        let mut json = serde_json::to_value(&commands).unwrap();
        assert!(v.is_valid(&json));
        json["commands"][0]["kind"] = "reverse".into();
        assert!(!v.is_valid(&json), "kind is drive or stop");
    }
}
