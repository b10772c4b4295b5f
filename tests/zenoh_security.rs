//! zenoh security switched on from a config file: user/password authentication and mutual
//! TLS. A peer without the credentials gets nothing and can inject nothing: its link is
//! refused, so each side times out naming the nodes it never met.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::{finish, free_port};

fn run_psi(args: &[String]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_psi"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("psi starts")
}

fn graph(dir: &Path, ns: &str) -> PathBuf {
    let g = dir.join("g.yaml");
    std::fs::write(
        &g,
        format!("name: secure\ntransport: zenoh\nzenoh: {{namespace: {ns}, peer_timeout_s: 20}}\nnodes:\n  - {{id: demos, operator: demo.tracks, machine: a, config: {{episodes: 3, frames: 20}}}}\n  - id: report\n    operator: demo.report\n    machine: b\n    config: {{out: {}}}\n    inputs: {{observed: demos/tracks, smoothed: demos/tracks}}\n", dir.join("report.json").display()),
    )
    .unwrap();
    g
}

/// Run producer (a) and consumer (b) with their config files; returns both outputs.
fn pair(
    dir: &Path,
    ns: &str,
    endpoint: &str,
    config_a: &Path,
    config_b: &Path,
    timeout_s: &str,
) -> (Output, Output) {
    let g = graph(dir, ns);
    let g = g.to_str().unwrap().to_string();
    let a = run_psi(&[
        "run".into(),
        g.clone(),
        "--quiet".into(),
        "--machine".into(),
        "a".into(),
        "--listen".into(),
        endpoint.into(),
        "--zenoh-config".into(),
        config_a.display().to_string(),
        "--peer-timeout".into(),
        timeout_s.into(),
    ]);
    std::thread::sleep(Duration::from_millis(300));
    let b = run_psi(&[
        "run".into(),
        g,
        "--quiet".into(),
        "--machine".into(),
        "b".into(),
        "--connect".into(),
        endpoint.into(),
        "--zenoh-config".into(),
        config_b.display().to_string(),
        "--peer-timeout".into(),
        timeout_s.into(),
    ]);
    (
        finish(a, Duration::from_secs(40)),
        finish(b, Duration::from_secs(40)),
    )
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn user_password_authentication_admits_only_peers_with_credentials() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let dict = dir.path().join("credentials.txt");
    std::fs::write(&dict, "psi-a:alpha-secret\npsi-b:beta-secret\n").unwrap();
    let conf = |name: &str, user: &str, password: &str| {
        common::usrpwd_config(dir.path(), name, &dict, user, password)
    };
    let a = conf("a.json5", "psi-a", "alpha-secret");
    let good = conf("good.json5", "psi-b", "beta-secret");
    let bad = conf("bad.json5", "psi-b", "guess");

    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let (pa, pb) = pair(dir.path(), "psi/test-auth", &ep, &a, &good, "15");
    assert!(
        pa.status.success() && pb.status.success(),
        "{}\n{}",
        text(&pa),
        text(&pb)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
            .unwrap();
    assert_eq!(report["episodes"].as_array().unwrap().len(), 3);

    std::fs::remove_file(dir.path().join("report.json")).unwrap();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let (pa, pb) = pair(dir.path(), "psi/test-auth", &ep, &a, &bad, "3");
    assert_eq!(pb.status.code(), Some(1), "a wrong password is refused");
    assert!(text(&pb).contains("`demos` (machine `a`)"), "{}", text(&pb));
    assert_eq!(pa.status.code(), Some(1));
    assert!(
        text(&pa).contains("`report` (machine `b`)"),
        "{}",
        text(&pa)
    );
    assert!(
        !dir.path().join("report.json").exists(),
        "nothing reached the unauthenticated peer"
    );
}

fn openssl(dir: &Path, args: &[&str]) {
    let o = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("openssl is installed");
    assert!(
        o.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A CA, and a certificate signed by it for 127.0.0.1 under `name`.
fn certificates(dir: &Path, ca: &str, names: &[&str]) {
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            &format!("{ca}.key"),
            "-out",
            &format!("{ca}.pem"),
            "-days",
            "2",
            "-subj",
            &format!("/CN={ca}"),
        ],
    );
    std::fs::write(
        dir.join("ext.cnf"),
        "subjectAltName=IP:127.0.0.1,DNS:localhost\n",
    )
    .unwrap();
    for n in names {
        openssl(
            dir,
            &[
                "req",
                "-newkey",
                "rsa:2048",
                "-nodes",
                "-keyout",
                &format!("{n}.key"),
                "-out",
                &format!("{n}.csr"),
                "-subj",
                "/CN=localhost",
            ],
        );
        openssl(
            dir,
            &[
                "x509",
                "-req",
                "-in",
                &format!("{n}.csr"),
                "-CA",
                &format!("{ca}.pem"),
                "-CAkey",
                &format!("{ca}.key"),
                "-CAcreateserial",
                "-out",
                &format!("{n}.pem"),
                "-days",
                "2",
                "-extfile",
                "ext.cnf",
            ],
        );
    }
}

#[test]
fn mutual_tls_admits_only_peers_with_a_certificate_from_the_ca() {
    let _turn = common::one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    certificates(d, "lab-ca", &["server", "client"]);
    certificates(d, "rogue-ca", &["rogue"]);
    let p = |f: &str| d.join(f).display().to_string();
    let listen_conf = d.join("listen.json5");
    std::fs::write(&listen_conf, format!(
        r#"{{ transport: {{ link: {{ tls: {{ root_ca_certificate: "{}", listen_private_key: "{}", listen_certificate: "{}", enable_mtls: true }} }} }} }}"#,
        p("lab-ca.pem"), p("server.key"), p("server.pem"))).unwrap();
    let connect_conf = |name: &str, ca: &str, cert: &str| {
        let c = d.join(name);
        std::fs::write(&c, format!(
            r#"{{ transport: {{ link: {{ tls: {{ root_ca_certificate: "{}", connect_private_key: "{}", connect_certificate: "{}", enable_mtls: true }} }} }} }}"#,
            p("lab-ca.pem").replace("lab-ca", ca), p(&format!("{cert}.key")), p(&format!("{cert}.pem")))).unwrap();
        c
    };
    let good = connect_conf("good.json5", "lab-ca", "client");
    let rogue = connect_conf("rogue.json5", "lab-ca", "rogue");

    let ep = format!("tls/127.0.0.1:{}", free_port());
    let (pa, pb) = pair(d, "psi/test-tls", &ep, &listen_conf, &good, "15");
    assert!(
        pa.status.success() && pb.status.success(),
        "{}\n{}",
        text(&pa),
        text(&pb)
    );
    assert!(d.join("report.json").exists());

    std::fs::remove_file(d.join("report.json")).unwrap();
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let (pa, pb) = pair(d, "psi/test-tls", &ep, &listen_conf, &rogue, "3");
    assert_eq!(
        pb.status.code(),
        Some(1),
        "a certificate from another CA is refused: {}",
        text(&pb)
    );
    assert_eq!(pa.status.code(), Some(1));
    assert!(!d.join("report.json").exists());
}
