/*
 * Decoding chosen rows of a JPEG image's luma with libjpeg (libjpeg-turbo's
 * jpeg_skip_scanlines), for src/frames/jpeg.rs.
 *
 * This is C because libjpeg reports errors through its error manager's
 * error_exit, which must not return: the only way back is longjmp, which
 * Rust cannot do across its frames. Nothing here keeps state between calls.
 */
#include <setjmp.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include <jpeglib.h>

struct failing {
    struct jpeg_error_mgr mgr; /* first: libjpeg sees a jpeg_error_mgr */
    jmp_buf back;
    char *message;
    size_t message_len;
};

static void fail(j_common_ptr cinfo) {
    struct failing *f = (struct failing *)cinfo->err;
    if (f->message != NULL && f->message_len > 0) {
        char text[JMSG_LENGTH_MAX];
        f->mgr.format_message(cinfo, text);
        snprintf(f->message, f->message_len, "%s", text);
    }
    longjmp(f->back, 1);
}

/* Warnings (corrupt data that libjpeg decodes past) are counted in
 * mgr.num_warnings, not printed: OpenCV's decoder also accepts such images. */
static void quiet(j_common_ptr cinfo) { (void)cinfo; }

/* Errors of `cinfo` go to `err` (the caller's setjmp), with the message in
 * `message`; warnings are quiet. */
static void prepare(struct jpeg_decompress_struct *cinfo, struct failing *err, char *message, size_t message_len) {
    memset(err, 0, sizeof *err);
    err->message = message;
    err->message_len = message_len;
    cinfo->err = jpeg_std_error(&err->mgr);
    err->mgr.error_exit = fail;
    err->mgr.output_message = quiet;
}

/*
 * Read the header of `data` (len bytes): its width and height. Returns 0, or
 * 1 when it is not a JPEG libjpeg reads (message in `message`).
 */
int swarmrig_jpeg_size(const unsigned char *data, unsigned long len, int *width, int *height, char *message,
                       size_t message_len) {
    struct jpeg_decompress_struct cinfo;
    struct failing err;
    prepare(&cinfo, &err, message, message_len);
    if (setjmp(err.back)) {
        jpeg_destroy_decompress(&cinfo);
        return 1;
    }
    jpeg_create_decompress(&cinfo);
    jpeg_mem_src(&cinfo, data, len);
    jpeg_read_header(&cinfo, TRUE);
    *width = (int)cinfo.image_width;
    *height = (int)cinfo.image_height;
    jpeg_destroy_decompress(&cinfo);
    return 0;
}

/*
 * Decode the luma of `data` into `out` (`height` rows of `stride` bytes, the
 * image `width` × `height`), only the rows of the `n_spans` half-open spans
 * [spans[2i], spans[2i + 1]), ascending and disjoint; the other rows of
 * `out` are left as they are. Rows after the last span are not decoded at
 * all; rows between spans are entropy-decoded and skipped.
 *
 * Returns 0; 1 when libjpeg cannot read it (message in `message`); 2 when
 * its size is not width × height; 3 when a span is out of order or range.
 */
int swarmrig_jpeg_gray_rows(const unsigned char *data, unsigned long len, unsigned char *out, int width, int height,
                            size_t stride, const int *spans, int n_spans, char *message, size_t message_len) {
    struct jpeg_decompress_struct cinfo;
    struct failing err;
    volatile int status = 0; /* volatile: it lives across setjmp */
    prepare(&cinfo, &err, message, message_len);
    if (setjmp(err.back)) {
        jpeg_destroy_decompress(&cinfo);
        return 1;
    }
    for (int i = 0; i < n_spans; i++) {
        int start = spans[2 * i], end = spans[2 * i + 1];
        int previous_end = i > 0 ? spans[2 * i - 1] : 0;
        if (start < previous_end || end < start || end > height) {
            return 3;
        }
    }
    jpeg_create_decompress(&cinfo);
    jpeg_mem_src(&cinfo, data, len);
    jpeg_read_header(&cinfo, TRUE);
    if ((int)cinfo.image_width != width || (int)cinfo.image_height != height || stride < (size_t)width) {
        jpeg_destroy_decompress(&cinfo);
        return 2;
    }
    cinfo.out_color_space = JCS_GRAYSCALE;
    jpeg_start_decompress(&cinfo);
    for (int i = 0; i < n_spans && status == 0; i++) {
        JDIMENSION start = (JDIMENSION)spans[2 * i], end = (JDIMENSION)spans[2 * i + 1];
        if (start > cinfo.output_scanline) {
            jpeg_skip_scanlines(&cinfo, start - cinfo.output_scanline);
        }
        while (cinfo.output_scanline < end) {
            JSAMPROW row = out + (size_t)cinfo.output_scanline * stride;
            if (jpeg_read_scanlines(&cinfo, &row, 1) != 1) {
                /* Suspended. Not from the memory source used here: for a
                 * truncated image it supplies an end marker (a warning) and
                 * the missing rows come out flat. Kept in case of a source
                 * that suspends. */
                snprintf(message, message_len, "the image data ends at row %u", cinfo.output_scanline);
                status = 1;
                break;
            }
        }
    }
    /* The rows below the last span are never decoded. */
    jpeg_abort_decompress(&cinfo);
    jpeg_destroy_decompress(&cinfo);
    return status;
}
