/* kernel_test_main.c -- main() for runtime_c's kernel unit tests as firmware images
 * (-DTENET_FW_KERNEL_TESTS=ON). The startup code calls main(void); the test's own
 * main(argc, argv) is compiled as tenet_kernel_main and run twice: every check, then the
 * digest (what `test_kernels_* --digest` prints on the host). Exit status: the checks'. */
int tenet_kernel_main(int argc, char **argv);

int main(void)
{
    static char name[] = "kernels", digest[] = "--digest";
    static char *argv[] = {name, digest, 0};
    int rc = tenet_kernel_main(1, argv);
    return rc != 0 ? rc : tenet_kernel_main(2, argv);
}
