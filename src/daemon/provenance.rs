//! Who may have sent a segment: what the fitter can say about the sender
//! of a calibration change (issue 14, item 4).
//!
//! zenoh 1.10's stable API hands a subscriber neither the publisher's
//! zenoh id nor the certificate of the link a sample came over (source
//! info and link info are `unstable`, and the source info is what the
//! publisher chose to send). So the fitter records the two things it can
//! know:
//!
//! * **the zenoh id the publisher states**: afmfit's clients attach their
//!   session's zenoh id to every segment (attachment `zid=<hex id>`, see
//!   [`SENDER_ATTACHMENT_PREFIX`]); it is the publisher's word, checked only
//!   for form;
//! * **who the fitter's access control lets publish on that key**: read
//!   from the `access_control` section of the fitter's own zenoh
//!   configuration. Under the TLS example (`examples/zenoh/tls-acl.json5`)
//!   each instrument's certificate may put on its own key only, so the key
//!   names the certificate (CN) that sent the segment: that is the
//!   authenticated part.

use std::collections::BTreeSet;
use zenoh::key_expr::KeyExpr;

/// Attachment of a segment put: `zid=` then the publisher's zenoh id in
/// hexadecimal (afmfit's clients set it; other publishers may).
pub const SENDER_ATTACHMENT_PREFIX: &str = "zid=";

/// The zenoh id a segment's attachment states, if it is one: `zid=`
/// followed by 1–32 hexadecimal digits; anything else is ignored.
///
/// ```
/// use afmfit::daemon::provenance::stated_sender;
/// assert_eq!(stated_sender(b"zid=1f2e3d"), Some("1f2e3d".to_string()));
/// assert_eq!(stated_sender(b"zid=not hex"), None);
/// assert_eq!(stated_sender(b""), None);
/// ```
pub fn stated_sender(attachment: &[u8]) -> Option<String> {
    let text = std::str::from_utf8(attachment).ok()?;
    let id = text.strip_prefix(SENDER_ATTACHMENT_PREFIX)?;
    (!id.is_empty() && id.len() <= 32 && id.bytes().all(|b| b.is_ascii_hexdigit()))
        .then(|| id.to_ascii_lowercase())
}

/// Who the fitter's access control allows to put on a key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PublishRight {
    /// No access control (or it is disabled): any peer that reaches the
    /// fitter.
    AnyPeer,
    /// Only peers matching these subjects (e.g. `certificate CN
    /// instrument-a`).
    Only(Vec<String>),
    /// Any peer but these subjects (default permission `allow`).
    AnyBut(Vec<String>),
}

impl std::fmt::Display for PublishRight {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PublishRight::AnyPeer => {
                f.write_str("no access control: any peer reaching the fitter may publish there")
            }
            PublishRight::Only(s) if s.is_empty() => {
                f.write_str("the access control lets no peer publish there")
            }
            PublishRight::Only(s) => write!(
                f,
                "the access control lets only {} publish there",
                s.join(", ")
            ),
            PublishRight::AnyBut(s) => write!(
                f,
                "the access control lets any peer but {} publish there",
                s.join(", ")
            ),
        }
    }
}

/// zenoh writes unset options as `null`: read them as empty.
fn null_as_empty<'de, D, T>(d: D) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de> + Default,
{
    use serde::Deserialize;
    Ok(Option::<T>::deserialize(d)?.unwrap_or_default())
}

#[derive(serde::Deserialize, Default)]
struct Acl {
    #[serde(default, deserialize_with = "null_as_empty")]
    enabled: bool,
    #[serde(default)]
    default_permission: Option<String>,
    #[serde(default, deserialize_with = "null_as_empty")]
    rules: Vec<Rule>,
    #[serde(default, deserialize_with = "null_as_empty")]
    subjects: Vec<Subject>,
    #[serde(default, deserialize_with = "null_as_empty")]
    policies: Vec<Policy>,
}

#[derive(serde::Deserialize)]
struct Rule {
    id: String,
    permission: String,
    #[serde(default)]
    flows: Option<Vec<String>>,
    #[serde(default, deserialize_with = "null_as_empty")]
    messages: Vec<String>,
    #[serde(default, deserialize_with = "null_as_empty")]
    key_exprs: Vec<String>,
}

#[derive(serde::Deserialize)]
struct Subject {
    id: String,
    #[serde(default, deserialize_with = "null_as_empty")]
    cert_common_names: Vec<String>,
    #[serde(default, deserialize_with = "null_as_empty")]
    usernames: Vec<String>,
    #[serde(default, deserialize_with = "null_as_empty")]
    interfaces: Vec<String>,
    #[serde(default, deserialize_with = "null_as_empty")]
    zids: Vec<String>,
    #[serde(default, deserialize_with = "null_as_empty")]
    link_protocols: Vec<String>,
}

#[derive(serde::Deserialize)]
struct Policy {
    #[serde(default, deserialize_with = "null_as_empty")]
    rules: Vec<String>,
    #[serde(default, deserialize_with = "null_as_empty")]
    subjects: Vec<String>,
}

impl Subject {
    /// How the subject is named in a message: by its attributes.
    fn describe(&self) -> Vec<String> {
        let mut out = Vec::new();
        let mut add = |what: &str, v: &[String]| {
            out.extend(v.iter().map(|x| format!("{what} {x}")));
        };
        add("certificate CN", &self.cert_common_names);
        add("username", &self.usernames);
        add("zenoh id", &self.zids);
        add("interface", &self.interfaces);
        add("link protocol", &self.link_protocols);
        if out.is_empty() {
            out.push(format!("subject {}", self.id));
        }
        out
    }
}

/// The fitter's access control, as far as puts it receives go.
#[derive(Default)]
pub struct PublishRights {
    acl: Option<Acl>,
}

impl PublishRights {
    /// Reads the `access_control` section of the fitter's zenoh
    /// configuration (none, or not enabled: [`PublishRight::AnyPeer`]).
    pub fn from_config(config: &zenoh::Config) -> Self {
        let acl = match config.get_json("access_control") {
            Ok(j) => match serde_json::from_str::<Acl>(&j) {
                Ok(a) => Some(a),
                Err(e) => {
                    tracing::warn!(
                        "cannot read the zenoh access control for calibration events: {e}"
                    );
                    None
                }
            },
            Err(_) => None,
        }
        .filter(|a| a.enabled);
        PublishRights { acl }
    }

    /// Who may put on `key` (a key without wildcards, e.g.
    /// `afm/instrument-a/segments`).
    pub fn for_key(&self, key: &str) -> PublishRight {
        let Some(acl) = &self.acl else {
            return PublishRight::AnyPeer;
        };
        let Ok(key) = KeyExpr::try_from(key) else {
            return PublishRight::Only(Vec::new());
        };
        let applies = |r: &Rule| {
            r.messages.iter().any(|m| m == "put")
                && r.flows
                    .as_ref()
                    .is_none_or(|f| f.iter().any(|x| x == "ingress"))
                && r.key_exprs
                    .iter()
                    .any(|k| KeyExpr::try_from(k.as_str()).is_ok_and(|k| k.includes(&key)))
        };
        // Subject ids with an allowing / a denying rule for the put.
        let mut allowed = BTreeSet::new();
        let mut denied = BTreeSet::new();
        for p in &acl.policies {
            for rid in &p.rules {
                let Some(rule) = acl.rules.iter().find(|r| &r.id == rid) else {
                    continue;
                };
                if !applies(rule) {
                    continue;
                }
                let into = if rule.permission == "deny" {
                    &mut denied
                } else {
                    &mut allowed
                };
                into.extend(p.subjects.iter().cloned());
            }
        }
        let describe = |ids: &BTreeSet<String>| -> Vec<String> {
            let set: BTreeSet<String> = acl
                .subjects
                .iter()
                .filter(|s| ids.contains(&s.id))
                .flat_map(Subject::describe)
                .collect();
            set.into_iter().collect()
        };
        if acl.default_permission.as_deref() == Some("allow") {
            let denied = describe(&denied);
            if denied.is_empty() {
                PublishRight::AnyPeer
            } else {
                PublishRight::AnyBut(denied)
            }
        } else {
            // Deny wins over allow for a subject with both.
            let ids: BTreeSet<String> = allowed.difference(&denied).cloned().collect();
            PublishRight::Only(describe(&ids))
        }
    }
}

/// The sentence a `calibration_changed` event ends with: who says it sent
/// the segment, and who could have.
pub fn describe_sender(stated: Option<&str>, key: &str, rights: &PublishRights) -> String {
    let stated = match stated {
        Some(zid) => format!("sent by zenoh peer {zid} (the id its publisher states)"),
        None => "the publisher did not state its zenoh id".to_string(),
    };
    format!("{stated}; on {key} {}", rights.for_key(key))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rights(json5: &str) -> PublishRights {
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", json5).unwrap();
        PublishRights::from_config(&c)
    }

    #[test]
    fn the_tls_example_names_one_certificate_per_instrument_key() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/zenoh/tls-acl.json5"),
        )
        .unwrap();
        let c = zenoh::Config::from_json5(&text).unwrap();
        let r = PublishRights::from_config(&c);
        assert_eq!(
            r.for_key("afm/instrument-a/segments"),
            PublishRight::Only(vec!["certificate CN instrument-a".into()])
        );
        assert_eq!(
            r.for_key("afm/instrument-b/segments"),
            PublishRight::Only(vec!["certificate CN instrument-b".into()])
        );
        assert_eq!(
            r.for_key("afm/somebody/segments"),
            PublishRight::Only(vec![])
        );
    }

    #[test]
    fn no_access_control_means_any_peer_and_deny_wins() {
        assert_eq!(
            PublishRights::default().for_key("afm/a/segments"),
            PublishRight::AnyPeer
        );
        assert_eq!(
            rights("{enabled: false}").for_key("afm/a/segments"),
            PublishRight::AnyPeer
        );
        let r = rights(
            r#"{enabled: true, default_permission: "allow",
                rules: [{id: "no", permission: "deny", messages: ["put"], key_exprs: ["afm/**"]}],
                subjects: [{id: "lo", interfaces: ["lo"]}],
                policies: [{rules: ["no"], subjects: ["lo"]}]}"#,
        );
        assert_eq!(
            r.for_key("afm/a/segments"),
            PublishRight::AnyBut(vec!["interface lo".into()])
        );
        assert!(r
            .for_key("afm/a/segments")
            .to_string()
            .contains("any peer but interface lo"));
    }

    #[test]
    fn only_well_formed_ids_are_taken_from_the_attachment() {
        assert_eq!(stated_sender(b"zid=ABCdef0123"), Some("abcdef0123".into()));
        assert_eq!(stated_sender(&[b'z', b'i', b'd', b'=', 0xff]), None);
        assert_eq!(
            stated_sender(format!("zid={}", "a".repeat(33)).as_bytes()),
            None
        );
        assert_eq!(stated_sender(b"zid="), None);
        assert_eq!(stated_sender(b"1234"), None);
    }
}
