//! Error chains as one line, for logs written without `anyhow` (library
//! code): `error: cause: cause…`, as `{:#}` prints an `anyhow` chain.

/// `e` and its sources, joined with `: `.
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

#[cfg(test)]
mod tests {
    /// An error with a cause.
    #[derive(Debug, thiserror::Error)]
    #[error("cannot create the recording s.mcap")]
    struct Create(#[source] std::io::Error);

    #[test]
    fn a_chain_names_every_cause() {
        let e = Create(std::io::Error::other("disk full"));
        assert_eq!(super::chain(&e), "cannot create the recording s.mcap: disk full");
    }
}
