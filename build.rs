//! Builds the small C part of the frames stage (`src/frames/jpeg_rows.c`:
//! decoding chosen rows of a JPEG with the system's libjpeg) and links
//! libjpeg, the library OpenCV already decodes with.

fn main() {
    println!("cargo:rerun-if-changed=src/frames/jpeg_rows.c");
    cc::Build::new()
        .file("src/frames/jpeg_rows.c")
        .warnings(true)
        .extra_warnings(true)
        .warnings_into_errors(true)
        .compile("swarmrig_jpeg_rows");
    println!("cargo:rustc-link-lib=jpeg");
}
