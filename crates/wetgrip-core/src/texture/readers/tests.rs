use super::*;

fn read(s: &str, o: ReadOptions) -> Result<Profile, TextureError> {
    read_profile(s.as_bytes(), &o)
}

#[test]
fn csv_two_columns_with_header_and_separators() {
    for text in [
        "distance,height\n0,1\n0.5,2\n1.0,3\n",
        "0;1\n0,5;2\n1,0;3\n",
        "0\t1\n0.5\t2\n1.0\t3\n",
        "# comment\n0 1\n0.5  2\n1.0 3\n",
    ] {
        let p = read(text, ReadOptions::default()).unwrap();
        assert_eq!(p.len(), 3, "{text}");
        assert!((p.x_m[1] - 0.5e-3).abs() < 1e-15);
        assert!((p.h_m[2] - 3e-3).abs() < 1e-15);
    }
}

#[test]
fn csv_one_column_needs_spacing() {
    let e = read("1\n2\n3\n", ReadOptions::default()).unwrap_err();
    assert!(matches!(e, TextureError::Invalid { ref field, .. } if field == "spacing_mm"));
    let p = read(
        "1\n\n2\nNaN\n3\n",
        ReadOptions {
            spacing_m: Some(1e-4),
            unit: Some(Unit::Um),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(p.len(), 4);
    assert!(p.h_m[2].is_nan());
    assert!((p.h_m[3] - 3e-6).abs() < 1e-18);
    assert!((p.x_m[3] - 3e-4).abs() < 1e-15);
}

#[test]
fn csv_errors_say_where() {
    let e = read("x,h\n0,1\n1,abc\n", ReadOptions::default()).unwrap_err();
    assert_eq!(
        e,
        TextureError::Parse {
            line: 3,
            column: 2,
            message: "height 'abc' is not a number".into()
        }
    );
    let e = read("0,1\n1,inf\n", ReadOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            TextureError::Parse {
                line: 2,
                column: 2,
                ..
            }
        ),
        "{e}"
    );
    let e = read("0,1\n1,2,3\n", ReadOptions::default()).unwrap_err();
    assert!(matches!(e, TextureError::Parse { line: 2, .. }), "{e}");
    let e = read("0,1\n", ReadOptions::default()).unwrap_err();
    assert!(matches!(e, TextureError::TooFewSamples { got: 1, need: 2 }));
    assert!(matches!(
        read("", ReadOptions::default()),
        Err(TextureError::Empty(_))
    ));
    let e = read("0,1\n1,2\n1,3\n", ReadOptions::default()).unwrap_err();
    assert!(matches!(
        e,
        TextureError::DuplicateDistance {
            first_line: 2,
            second_line: 3,
            ..
        }
    ));
}

#[test]
fn json_both_shapes() {
    let p = read(
        r#"{"unit":"mm","spacing_mm":0.5,"heights":[1,null,3]}"#,
        ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(p.len(), 3);
    assert!(p.h_m[1].is_nan());
    assert!((p.x_m[2] - 1e-3).abs() < 1e-15);
    let p = read(
        r#"{"unit":"um","x":[2,0,1],"heights":[3,1,2]}"#,
        ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(p.h_m, vec![1e-6, 2e-6, 3e-6]);
    let e = read(r#"{"unit":"mm","heights":[1,2]}"#, ReadOptions::default()).unwrap_err();
    assert!(matches!(e, TextureError::Invalid { .. }));
    let e = read(
        "{\"unit\":\"mm\",\n\"heigths\":[1,2]}",
        ReadOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, TextureError::Parse { line: 2, .. }), "{e}");
    let e = read(
        r#"{"unit":"furlong","spacing_mm":1,"heights":[1,2]}"#,
        ReadOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("furlong"));
}

#[test]
fn captif_format_unsorted_with_nan() {
    let text = "Road Name\tCAPTIF\t\nRef Station\t0\t\n*****DATA*****\t\t\nData Point No:\tDistance (mm)\tDepth (mm)\n1.000\t0.000\t-3.0\n3.000\t0.075\tNaN\n2.000\t0.037\t-2.9\n";
    assert_eq!(detect_format(text), Format::Captif);
    let p = read(text, ReadOptions::default()).unwrap();
    assert_eq!(p.len(), 3);
    assert!((p.x_m[1] - 0.037e-3).abs() < 1e-15);
    assert!((p.h_m[1] + 2.9e-3).abs() < 1e-15);
    assert!(p.h_m[2].is_nan());
    let bad = "*****DATA*****\nData Point No:\tDistance (mm)\tDepth (mm)\n1\t0.0\t1\n2\tx\t1\n";
    assert!(matches!(
        read(bad, ReadOptions::default()),
        Err(TextureError::Parse {
            line: 4,
            column: 2,
            ..
        })
    ));
}

#[test]
fn erd_format() {
    let text = "ERDFILEV2.00\n      2,      4,     -1,      1,      5,       0.2500,     -1,\nTITLE   test\nUNITSNAMmm      in      \nXUNITS  mm\nEND\n 1.0 10.0\n 2.0 20.0\n 3.0, 30.0\n NaN 40.0\n";
    assert_eq!(detect_format(text), Format::Erd);
    let p = read(text, ReadOptions::default()).unwrap();
    assert_eq!(p.len(), 4);
    assert!((p.x_m[3] - 0.75e-3).abs() < 1e-15);
    assert!((p.h_m[2] - 3e-3).abs() < 1e-15);
    assert!(p.h_m[3].is_nan());
    let p2 = read(
        text,
        ReadOptions {
            channel: Some(2),
            ..Default::default()
        },
    )
    .unwrap();
    assert!((p2.h_m[0] - 10.0 * 0.0254).abs() < 1e-12);
    let short = "ERDFILEV2.00\n1, 5, -1, 1, 5, 0.25, -1\nEND\n1\n2\n";
    assert!(read(short, ReadOptions::default())
        .unwrap_err()
        .to_string()
        .contains("announces 5"));
}

#[test]
fn psd_csv_reads_and_rejects() {
    let t = read_psd_csv(b"# lab spectrum\nq_per_m,c2d_m4\n100,1e-12\n1000,1e-16\n").unwrap();
    use super::super::spectrum::IsotropicSpectrum;
    assert_eq!(t.q_range(), Some((100.0, 1000.0)));
    let e = read_psd_csv(b"100,1e-12\n1000,x\n").unwrap_err();
    assert!(
        matches!(
            e,
            TextureError::Parse {
                line: 2,
                column: 2,
                ..
            }
        ),
        "{e}"
    );
    assert!(read_psd_csv(b"100,1e-12\n50,1e-16\n").is_err());
}

#[test]
fn real_captif_file_reads() {
    let bytes =
        include_bytes!("../../../../../data/profiles/captif/20211011_aylesbury_dec_station_0.dat");
    let p = read_profile(bytes, &ReadOptions::default()).unwrap();
    assert_eq!(p.len(), 51_067);
    assert!(p.x_m.windows(2).all(|w| w[0] < w[1]));
}

#[test]
fn only_lines_the_reader_reads_count_towards_the_reservation() {
    assert_eq!(sample_lines(""), 0);
    assert_eq!(sample_lines("\n\n\n"), 0);
    assert_eq!(sample_lines("x,h\n# c\n1,2\n\n3,4"), 3);
    assert_eq!(sample_lines("1,2\n3,4\n"), 2);
    // Dropouts without a digit are samples too: all four reserved.
    assert_eq!(sample_lines("1\nNaN\nNA\n2\r\n"), 4);
}
