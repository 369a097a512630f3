//! A copied binary stands alone: the `server` binary, copied into an empty folder and started
//! there, serves the labelling page and every script and style it loads (`web/static/` is built
//! in), and its log lines on a pipe carry no colour codes.

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};

use reqwest::StatusCode;
use reqwest::header::{COOKIE, LOCATION, SET_COOKIE};

#[tokio::test]
async fn a_copied_binary_serves_the_labelling_page_and_its_scripts_from_an_empty_folder() {
    let dir = tempfile::tempdir().expect("temp dir");
    let binary = dir.path().join("server");
    std::fs::copy(env!("CARGO_BIN_EXE_server"), &binary).expect("copy the binary");
    let run = |args: &[&str]| {
        let mut command = Command::new(&binary);
        command
            .args(args)
            .current_dir(dir.path())
            .env("RUST_LOG", "info")
            .env_remove("RLHF_WEB_DIR")
            .env_remove("RLHF_DATABASE_URL")
            .env_remove("RLHF_ADMIN_TOKEN")
            .env_remove("NO_COLOR");
        command
    };

    // The default database (data/rlhf.db) is created in the empty folder.
    let added = run(&["labeller", "add", "ada"])
        .output()
        .expect("labeller add runs");
    assert!(added.status.success(), "{added:?}");
    let token = String::from_utf8(added.stdout).expect("utf-8");
    let token = token.trim();

    let mut server = run(&["--bind", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the copied binary starts");
    let stdout = server.stdout.take().expect("piped stdout");
    let address = BufReader::new(stdout)
        .lines()
        .map(|line| line.expect("a line"))
        .find_map(|line| line.strip_prefix("listening on ").map(str::to_owned))
        .expect("it listens");

    let client = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .expect("client");
    let confirm = client
        .get(format!("{address}/label?token={token}"))
        .send()
        .await
        .expect("the sign-in link");
    assert_eq!(confirm.status(), StatusCode::OK);
    assert!(
        confirm
            .text()
            .await
            .expect("html")
            .contains("Sign in as ada?")
    );
    let signed_in = client
        .post(format!("{address}/label"))
        .header("content-type", "application/x-www-form-urlencoded")
        .header("origin", &address)
        .body(format!("token={token}"))
        .send()
        .await
        .expect("sign in");
    assert_eq!(signed_in.status(), StatusCode::SEE_OTHER);
    assert_eq!(signed_in.headers()[LOCATION], "/label");
    let cookie = signed_in.headers()[SET_COOKIE]
        .to_str()
        .expect("ascii")
        .split(';')
        .next()
        .expect("name=value")
        .to_owned();
    let page = client
        .get(format!("{address}/label"))
        .header(COOKIE, &cookie)
        .send()
        .await
        .expect("the page");
    assert_eq!(page.status(), StatusCode::OK);
    let html = page.text().await.expect("html");

    // Every script and style the page loads.
    let assets: Vec<&str> = html
        .split(['"', '\''])
        .filter(|part| part.starts_with("/static/"))
        .collect();
    assert!(assets.contains(&"/static/label.js"), "{html}");
    assert!(assets.contains(&"/static/style.css"), "{html}");
    for asset in &assets {
        let response = client
            .get(format!("{address}{asset}"))
            .send()
            .await
            .expect("sent");
        assert_eq!(response.status(), StatusCode::OK, "{asset}");
        let expected = if asset.ends_with(".js") {
            "text/javascript"
        } else {
            "text/css"
        };
        assert!(
            response.headers()["content-type"]
                .to_str()
                .expect("ascii")
                .starts_with(expected),
            "{asset}"
        );
        assert!(!response.bytes().await.expect("body").is_empty(), "{asset}");
    }

    server.kill().expect("stop");
    server.wait().expect("reaped");
    let mut log = String::new();
    server
        .stderr
        .take()
        .expect("piped stderr")
        .read_to_string(&mut log)
        .expect("the log");
    assert!(log.contains("a labeller signed in"), "{log}");
    assert!(!log.contains('\u{1b}'), "colour codes in a pipe: {log:?}");
}
