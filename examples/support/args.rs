//! `--name value` options of the small study examples (fig1, rve_noise, bifurcation).

/// The value after `name` in `args`, parsed, or `default` when the option is absent.
/// Panics with the option's name on a value that does not parse.
pub fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|k| args.get(k + 1))
        .map(|v| {
            v.parse()
                .unwrap_or_else(|_| panic!("bad value for {name}: {v}"))
        })
        .unwrap_or(default)
}
