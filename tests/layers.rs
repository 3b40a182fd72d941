//! The modules of `src/` form layers: no module uses, directly or through others, a module
//! that uses it. Checked on the module graph at two granularities: the top-level modules
//! (`cli`, `experiments`, `learn`, ...) and the submodules of `learn/`, `model/` and `probe/`
//! (`learn::rollout`, `model::fused`, ...). The graph comes from a scan of the source text:
//! every `crate::`, `super::` and `self::` path (`use` trees included), and in a module's own
//! file the paths through its child modules; comments and string literals are skipped, and
//! names re-exported with `pub use` are followed to the module that defines them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The directories whose submodules must form layers among themselves too.
const SUBMODULE_GROUPS: [&str; 3] = ["learn", "model", "probe"];

type Module = Vec<String>;

/// One path a file names: where, and the module path it starts from after `crate`/`super`/`self`.
struct PathUse {
    line: usize,
    path: Vec<String>,
    /// `pub use ... as name`: the name it gives (`None` for a plain use or a path in code).
    reexport: Option<String>,
}

/// An edge of the module graph with the first place that makes it.
#[derive(Default)]
struct Graph {
    edges: BTreeMap<String, BTreeMap<String, String>>,
}

impl Graph {
    fn add(&mut self, from: String, to: String, why: String) {
        self.edges.entry(to.clone()).or_default();
        self.edges.entry(from).or_default().entry(to).or_insert(why);
    }

    fn has(&self, from: &str, to: &str) -> bool {
        self.edges.get(from).is_some_and(|e| e.contains_key(to))
    }

    /// Every cycle, one per strongly connected component of more than one module, as the
    /// modules along it (the first repeated at the end) and the place that makes each edge.
    fn cycles(&self) -> Vec<String> {
        let nodes: Vec<&String> = self.edges.keys().collect();
        let reach = |from: &str| {
            let mut seen = BTreeSet::new();
            let mut stack = vec![from.to_string()];
            while let Some(n) = stack.pop() {
                for m in self.edges[&n].keys() {
                    if seen.insert(m.clone()) {
                        stack.push(m.clone());
                    }
                }
            }
            seen
        };
        let mut done = BTreeSet::new();
        let mut out = Vec::new();
        for n in nodes {
            if done.contains(n) || !reach(n).contains(n) {
                continue;
            }
            // The shortest way back to `n` (breadth first).
            let mut prev: BTreeMap<String, String> = BTreeMap::new();
            let mut queue = std::collections::VecDeque::from([n.clone()]);
            'search: while let Some(a) = queue.pop_front() {
                for b in self.edges[&a].keys() {
                    if b == n {
                        prev.insert(format!("{n}#end"), a.clone());
                        break 'search;
                    }
                    if !prev.contains_key(b) {
                        prev.insert(b.clone(), a.clone());
                        queue.push_back(b.clone());
                    }
                }
            }
            let mut path = vec![n.clone()];
            let mut at = prev[&format!("{n}#end")].clone();
            while &at != n {
                path.push(at.clone());
                at = prev[&at].clone();
            }
            path.push(n.clone());
            path.reverse();
            let steps: Vec<String> = path
                .windows(2)
                .map(|w| format!("  {} -> {}: {}", w[0], w[1], self.edges[&w[0]][&w[1]]))
                .collect();
            out.push(format!("{}\n{}", path.join(" -> "), steps.join("\n")));
            // Report the component once.
            let from_n = reach(n);
            for m in &from_n {
                if reach(m).contains(n) {
                    done.insert(m.clone());
                }
            }
        }
        out
    }

    /// The modules by layer: each uses only modules of lower layers (for an acyclic graph).
    fn layers(&self) -> Vec<Vec<String>> {
        let mut level: BTreeMap<&String, usize> = BTreeMap::new();
        let mut changed = true;
        while changed {
            changed = false;
            for (n, e) in &self.edges {
                let l = e
                    .keys()
                    .map(|m| level.get(m).map_or(0, |l| l + 1))
                    .max()
                    .unwrap_or(0);
                if level.get(n) != Some(&l) && l <= self.edges.len() {
                    level.insert(n, l);
                    changed = true;
                }
            }
        }
        let mut out: Vec<Vec<String>> = Vec::new();
        for (n, l) in level {
            out.resize(out.len().max(l + 1), Vec::new());
            out[l].push(n.clone());
        }
        out
    }
}

/// `src/a/b.rs`, `src/a/b/mod.rs` -> `a::b`; `src/lib.rs` -> the crate root.
fn module_of(rel: &str) -> Module {
    let rel = rel.strip_suffix(".rs").expect("a .rs file");
    let mut parts: Vec<String> = rel.split('/').map(String::from).collect();
    if matches!(parts.last().map(String::as_str), Some("mod" | "lib")) {
        parts.pop();
    }
    parts
}

/// The source with comments, string and character literals blanked (newlines kept).
fn strip(src: &str) -> String {
    let c: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let blank = |out: &mut String, ch: char| out.push(if ch == '\n' { '\n' } else { ' ' });
    let ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    let mut i = 0;
    while i < c.len() {
        let next = c.get(i + 1).copied();
        if c[i] == '/' && next == Some('/') {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if c[i] == '/' && next == Some('*') {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    blank(&mut out, c[i]);
                    i += 1;
                }
            }
        } else if c[i] == 'r'
            && (i == 0 || !ident(c[i - 1]) || c[i - 1] == 'b')
            && matches!(next, Some('"' | '#'))
        {
            // A raw string r#"..."#, or just an identifier starting with r.
            let mut j = i + 1;
            while c.get(j) == Some(&'#') {
                j += 1;
            }
            if c.get(j) != Some(&'"') {
                out.push(c[i]);
                i += 1;
                continue;
            }
            let hashes = j - i - 1;
            j += 1;
            while j < c.len() && !(c[j] == '"' && (1..=hashes).all(|h| c.get(j + h) == Some(&'#')))
            {
                blank(&mut out, c[j]);
                j += 1;
            }
            i = j + 1 + hashes;
        } else if c[i] == '"' {
            i += 1;
            while i < c.len() && c[i] != '"' {
                if c[i] == '\\' {
                    i += 1;
                }
                if i < c.len() {
                    blank(&mut out, c[i]);
                }
                i += 1;
            }
            i += 1;
        } else if c[i] == '\'' && next == Some('\\') {
            // An escaped character literal.
            i += 3;
            while i < c.len() && c[i] != '\'' {
                i += 1;
            }
            i += 1;
        } else if c[i] == '\'' && c.get(i + 2) == Some(&'\'') {
            i += 3;
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    Sep,
    Punct(char),
}

fn tokens(text: &str) -> Vec<(Tok, usize)> {
    let c: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let (mut i, mut line) = (0, 1);
    while i < c.len() {
        let ch = c[i];
        if ch == '\n' {
            line += 1;
            i += 1;
        } else if ch.is_whitespace() {
            i += 1;
        } else if ch.is_alphanumeric() || ch == '_' || ch == '$' {
            let start = i;
            i += 1;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            out.push((Tok::Ident(c[start..i].iter().collect()), line));
        } else if ch == ':' && c.get(i + 1) == Some(&':') {
            out.push((Tok::Sep, line));
            i += 2;
        } else {
            out.push((Tok::Punct(ch), line));
            i += 1;
        }
    }
    out
}

fn ident(t: Option<&(Tok, usize)>) -> Option<&str> {
    match t {
        Some((Tok::Ident(s), _)) => Some(s),
        _ => None,
    }
}

/// The leaves of a `use` tree from `toks[*k]` on, each with its `as` name if any.
fn use_tree(
    toks: &[(Tok, usize)],
    k: &mut usize,
    prefix: Vec<String>,
) -> Vec<(Vec<String>, Option<String>)> {
    let mut path = prefix;
    let mut out = Vec::new();
    loop {
        match toks.get(*k).map(|t| &t.0) {
            Some(Tok::Ident(s)) => {
                path.push(s.clone());
                *k += 1;
            }
            Some(Tok::Punct('*')) => {
                *k += 1;
                path.push("*".into());
                out.push((path, None));
                return out;
            }
            Some(Tok::Punct('{')) => {
                *k += 1;
                while !matches!(toks.get(*k).map(|t| &t.0), Some(Tok::Punct('}')) | None) {
                    out.extend(use_tree(toks, k, path.clone()));
                    if matches!(toks.get(*k).map(|t| &t.0), Some(Tok::Punct(','))) {
                        *k += 1;
                    }
                }
                *k += 1;
                return out;
            }
            _ => break,
        }
        if matches!(toks.get(*k).map(|t| &t.0), Some(Tok::Sep)) {
            *k += 1;
        } else {
            break;
        }
    }
    let mut alias = None;
    if ident(toks.get(*k)) == Some("as") {
        alias = ident(toks.get(*k + 1)).map(String::from);
        *k += 2;
    }
    if path.last().map(String::as_str) == Some("self") {
        path.pop();
    }
    out.push((path, alias));
    out
}

/// Every path the file of `module` names, made absolute (from the crate root).
fn paths_of(module: &Module, src: &str, modules: &BTreeSet<Module>) -> Vec<PathUse> {
    let toks = tokens(&strip(src));
    let children: BTreeSet<&str> = modules
        .iter()
        .filter(|m| m.len() == module.len() + 1 && m.starts_with(module))
        .map(|m| m[module.len()].as_str())
        .collect();
    // Brace stack: the inline module (`mod tests { .. }`) each `{` opens, if any.
    let mut braces: Vec<Option<String>> = Vec::new();
    let mut pending_mod: Option<String> = None;
    let mut out = Vec::new();
    let mut k = 0;
    while k < toks.len() {
        let current: Module = module
            .iter()
            .cloned()
            .chain(braces.iter().flatten().cloned())
            .collect();
        let absolute = |p: &[String]| -> Option<Vec<String>> {
            let (first, rest) = p.split_first()?;
            let mut base = current.clone();
            let mut rest = rest;
            match first.as_str() {
                "crate" | "$crate" => base.clear(),
                "self" => {}
                "super" => {
                    base.pop();
                    while rest.first().map(String::as_str) == Some("super") {
                        base.pop();
                        rest = &rest[1..];
                    }
                }
                child if current.len() == module.len() && children.contains(child) => {
                    base.push(child.to_string())
                }
                _ => return None,
            }
            base.extend(rest.iter().cloned());
            Some(base)
        };
        let line = toks[k].1;
        match &toks[k].0 {
            Tok::Punct('{') => {
                braces.push(pending_mod.take());
                k += 1;
            }
            Tok::Punct('}') => {
                braces.pop();
                k += 1;
            }
            Tok::Punct(';') => {
                pending_mod = None;
                k += 1;
            }
            Tok::Ident(s) if s == "mod" => {
                pending_mod = ident(toks.get(k + 1)).map(String::from);
                k += 2;
            }
            Tok::Ident(s) if s == "use" => {
                let public = k > 0
                    && (ident(toks.get(k - 1)) == Some("pub") || toks[k - 1].0 == Tok::Punct(')'));
                k += 1;
                if toks.get(k).map(|t| &t.0) == Some(&Tok::Sep) {
                    k += 1;
                }
                for (p, alias) in use_tree(&toks, &mut k, Vec::new()) {
                    if let Some(abs) = absolute(&p) {
                        let name = alias.or_else(|| p.last().cloned()).filter(|n| n != "*");
                        out.push(PathUse {
                            line,
                            path: abs,
                            reexport: if public { name } else { None },
                        });
                    }
                }
            }
            Tok::Ident(s)
                if toks.get(k + 1).map(|t| &t.0) == Some(&Tok::Sep)
                    && (k == 0 || !matches!(toks[k - 1].0, Tok::Sep | Tok::Punct('.'))) =>
            {
                let mut p = vec![s.clone()];
                k += 2;
                while let Some(seg) = ident(toks.get(k)) {
                    p.push(seg.to_string());
                    k += 1;
                    if toks.get(k).map(|t| &t.0) == Some(&Tok::Sep) {
                        k += 1;
                    } else {
                        break;
                    }
                }
                if let Some(abs) = absolute(&p) {
                    out.push(PathUse {
                        line,
                        path: abs,
                        reexport: None,
                    });
                }
            }
            _ => k += 1,
        }
    }
    out
}

/// The module a path names: its longest prefix that is a module, or, where the rest starts
/// with a name that module re-exports, the module behind that name.
fn resolve(
    path: &[String],
    modules: &BTreeSet<Module>,
    reexports: &BTreeMap<Module, BTreeMap<String, Vec<String>>>,
    depth: usize,
) -> Module {
    let n = (0..=path.len())
        .rev()
        .find(|&n| modules.contains(&path[..n].to_vec()))
        .unwrap_or(0);
    let (m, rest) = (path[..n].to_vec(), &path[n..]);
    if let (Some(first), true) = (rest.first(), depth < 16) {
        if let Some(target) = reexports.get(&m).and_then(|r| r.get(first)) {
            if target.as_slice() != path {
                let mut p = target.clone();
                p.extend(rest[1..].iter().cloned());
                return resolve(&p, modules, reexports, depth + 1);
            }
        }
    }
    m
}

/// The module graphs of a source tree (`files`: path under `src/`, text): the top-level one
/// and one per group of [`SUBMODULE_GROUPS`] (the group's own file is the node `group`).
fn graphs(files: &[(String, String)], groups: &[&str]) -> (Graph, BTreeMap<String, Graph>) {
    let modules: BTreeSet<Module> = files.iter().map(|(rel, _)| module_of(rel)).collect();
    let scanned: Vec<(String, Module, Vec<PathUse>)> = files
        .iter()
        .map(|(rel, src)| {
            let m = module_of(rel);
            let p = paths_of(&m, src, &modules);
            (rel.clone(), m, p)
        })
        .collect();
    let mut reexports: BTreeMap<Module, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for (_, m, uses) in &scanned {
        for u in uses {
            if let Some(name) = &u.reexport {
                reexports
                    .entry(m.clone())
                    .or_default()
                    .insert(name.clone(), u.path.clone());
            }
        }
    }
    let mut top = Graph::default();
    let mut sub: BTreeMap<String, Graph> = groups
        .iter()
        .map(|g| (g.to_string(), Graph::default()))
        .collect();
    for (rel, from, uses) in &scanned {
        if from.is_empty() {
            continue; // the crate root only re-exports
        }
        top.edges.entry(from[0].clone()).or_default();
        if let Some(g) = sub.get_mut(&from[0]) {
            g.edges
                .entry(from[..from.len().min(2)].join("::"))
                .or_default();
        }
        for u in uses {
            let to = resolve(&u.path, &modules, &reexports, 0);
            if to.is_empty() {
                continue;
            }
            let why = format!("src/{rel}:{} `{}`", u.line, u.path.join("::"));
            if from[0] != to[0] {
                top.add(from[0].clone(), to[0].clone(), why.clone());
            }
            if let Some(g) = sub.get_mut(&from[0]).filter(|_| from[0] == to[0]) {
                let (a, b) = (
                    from[..from.len().min(2)].join("::"),
                    to[..to.len().min(2)].join("::"),
                );
                if a != b {
                    g.add(a, b, why);
                }
            }
        }
    }
    (top, sub)
}

fn source_tree() -> Vec<(String, String)> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<(String, String)>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, root, out);
            } else if p.extension().is_some_and(|e| e == "rs") {
                let rel = p
                    .strip_prefix(root)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/");
                // `main.rs` is the binary, a crate of its own.
                if rel != "main.rs" {
                    out.push((rel, std::fs::read_to_string(&p).unwrap()));
                }
            }
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut out = Vec::new();
    walk(&root, &root, &mut out);
    out
}

fn print_layers(name: &str, g: &Graph) {
    eprintln!("{name}:");
    for (i, l) in g.layers().iter().enumerate() {
        eprintln!("  layer {i}: {}", l.join(" "));
    }
}

#[test]
fn the_modules_of_src_form_layers() {
    let (top, sub) = graphs(&source_tree(), &SUBMODULE_GROUPS);
    // The scan sees the imports it must see (else an empty graph would pass).
    for (a, b) in [
        ("cli", "experiments"),
        ("experiments", "run"),
        ("run", "learn"),
        ("learn", "probe"),
        ("probe", "episode"),
        ("learn", "model"),
    ] {
        assert!(top.has(a, b), "no edge {a} -> {b} found");
    }
    assert!(sub["learn"].has("learn::rollout", "learn::rial"));
    assert!(sub["model"].has("model::step", "model::fused"));
    // Through the re-export `learn::Trainer` (defined in `learn::dial`).
    assert!(sub["learn"].has("learn::evaluate", "learn::dial"));
    print_layers("top-level modules", &top);
    let mut cycles = top.cycles();
    for (name, g) in &sub {
        print_layers(&format!("submodules of {name}"), g);
        cycles.extend(g.cycles());
    }
    assert!(cycles.is_empty(), "import cycles:\n{}", cycles.join("\n"));
}

/// The scanner on a small tree: `use` trees, `super` inside an inline module, re-exports
/// followed to their module, comments and strings ignored, and a cycle named with its places.
#[test]
fn the_scan_finds_a_cycle_and_ignores_comments_and_strings() {
    let files: Vec<(String, String)> = [
        ("lib.rs", "pub mod a;\npub mod b;\npub use a::Thing;\n"),
        ("a/mod.rs", "pub mod x;\npub mod y;\npub use x::{X as Thing, X};\n"),
        (
            "a/x.rs",
            "use super::y::Y; // crate::b::Z\n/* crate::b::Z */ fn f() { let s = \"crate::b::Z\"; let c = '\"'; let r = r#\"crate::b::Z\"#; }\n",
        ),
        (
            "a/y.rs",
            "#[cfg(test)]\nmod tests {\n    use super::*;\n    use super::super::x;\n}\npub fn g<'a>(v: &'a str) { crate::a::X::new(); }\n",
        ),
        ("b.rs", "use crate::{a::y::{self, g}, Thing};\n"),
    ]
    .iter()
    .map(|(p, s)| (p.to_string(), s.to_string()))
    .collect();
    let (top, sub) = graphs(&files, &["a"]);
    assert!(top.has("b", "a"));
    assert!(!top.has("a", "b"), "a comment or string was read as a path");
    assert!(top.cycles().is_empty());
    let a = &sub["a"];
    assert!(a.has("a::x", "a::y"));
    // `crate::a::X` is `a::x::X` through the re-export.
    assert!(a.has("a::y", "a::x"));
    let cycles = a.cycles();
    assert_eq!(cycles.len(), 1, "{cycles:?}");
    assert!(
        cycles[0].starts_with("a::x -> a::y -> a::x"),
        "{}",
        cycles[0]
    );
    assert!(cycles[0].contains("src/a/y.rs:4"), "{}", cycles[0]);
}
