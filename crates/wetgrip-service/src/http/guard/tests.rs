use super::*;
use axum::body::Body;
use axum::http::{Request, StatusCode};
use axum::routing::get;
use tower::ServiceExt;

async fn boom() -> &'static str {
    panic!("boom at the handler")
}

// Issue 16, defect 10: a panic returned no problem+json (the connection
// was reset). The router's panic layer answers one, with an error id.
#[tokio::test]
async fn a_panicking_handler_answers_problem_json() {
    let app = axum::Router::new()
        .route("/boom", get(boom))
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(panicked));
    let r = app
        .oneshot(Request::get("/boom").body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::INTERNAL_SERVER_ERROR);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    assert_eq!(r.headers()["x-content-type-options"], "nosniff");
    let body = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    let detail = v["detail"].as_str().unwrap();
    assert!(detail.contains("error id"), "{detail}");
    assert!(
        !detail.contains("boom"),
        "the panic's text stays in the log: {detail}"
    );
}

#[test]
fn the_allowed_hosts_are_the_bind_address_loopback_names_and_the_configured() {
    let h = allowed_hosts(
        "127.0.0.1:8080".parse().unwrap(),
        &["Wetgrip.Example".into()],
    );
    for ok in [
        "127.0.0.1:8080",
        "localhost:8080",
        "[::1]:8080",
        "wetgrip.example:8080",
        "wetgrip.example",
    ] {
        assert!(h.contains(ok), "{ok}");
    }
    assert!(!h.contains("evil.example:8080"));
    assert!(!h.contains("localhost:9090"));
    let h = allowed_hosts("10.0.0.5:80".parse().unwrap(), &[]);
    assert!(
        !h.contains("localhost:80"),
        "localhost only when bound to loopback"
    );
}
